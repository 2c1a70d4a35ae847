"""Regenerate bad/*.toml: malformed variants of tiny.toml, each headed by '# expect: <message fragment>'.

Run from this folder: python make_bad.py
"""

from pathlib import Path

HERE = Path(__file__).parent
BASE = "\n".join(line for line in (HERE / "tiny.toml").read_text().splitlines() if not line.startswith("#")) + "\n"


def sub(old: str, new: str) -> str:
    assert old in BASE, old
    return BASE.replace(old, new, 1)


CASES = {
    "empty_axis": ("[grid].lam: empty axis", sub("lam = [0.3, 2.0, 6.0]", "lam = []")),
    "unknown_top_table": ("grd: unknown key", sub("[grid]", "[grd]")),
    "unknown_grid_key": ("[grid].lamda: unknown key", sub("lam = [0.3, 2.0, 6.0]", "lam = [0.3]\nlamda = [0.3]")),
    "unknown_fixed_key": ("[fixed].gamma: unknown key", sub("beta = 5.0", "beta = 5.0\ngamma = 1.0")),
    "negative_N": ("[grid].N: must be >= 1, got -5", sub("N = 5", "N = [-5]")),
    "fractional_N": ("[grid].N: must be a whole number", sub("N = 5", "N = [10.5]")),
    "nan_lam": ("[grid].lam: must be finite", sub("lam = [0.3, 2.0, 6.0]", "lam = [0.3, nan]")),
    "inf_D": ("[fixed].D: must be finite", sub("D = 12.0", "D = inf")),
    "T_dt_mismatch": ("[fixed].T: 20.01 is not a positive whole multiple of dt", sub("T = 20.0", "T = 20.01")),
    "save_interval_dt_mismatch": (
        "[fixed].save_interval: 0.07 is not a positive whole multiple of dt",
        sub("save_interval = 1.0", "save_interval = 0.07"),
    ),
    "T_save_mismatch": (
        "[fixed].T: 20.0 is not a whole multiple of save_interval = 3.0",
        sub("save_interval = 1.0", "save_interval = 3.0"),
    ),
    "string_beta": ("[fixed].beta: must be a number, got a string", sub("beta = 5.0", 'beta = "five"')),
    "bool_alpha": ("[grid].alpha: must be a number, got a boolean", sub("alpha = 1.0", "alpha = [true]")),
    "missing_theta": ("[grid].theta: missing axis", sub("theta = [0.0, 0.2]\n", "")),
    "missing_dt": ("[fixed].dt: missing", sub("dt = 0.05\n", "")),
    "zero_seeds": ("[grid].seeds: must be >= 1, got 0", sub("seeds = 2", "seeds = 0")),
    "range_num_zero": (
        "[grid].lam: empty axis (num = 0)",
        sub("lam = [0.3, 2.0, 6.0]", "lam = {start = 0.1, stop = 1.0, num = 0}"),
    ),
    "log_range_nonpositive": (
        "[grid].lam: log spacing needs start > 0",
        sub("lam = [0.3, 2.0, 6.0]", "lam = {start = 0.0, stop = 1.0, num = 5, log = true}"),
    ),
    "range_missing_num": (
        "[grid].lam: range needs 'num'",
        sub("lam = [0.3, 2.0, 6.0]", "lam = {start = 0.1, stop = 1.0}"),
    ),
    "range_unknown_key": (
        "[grid].lam: unknown range key 'step'",
        sub("lam = [0.3, 2.0, 6.0]", "lam = {start = 0.1, stop = 1.0, num = 3, step = 0.1}"),
    ),
    "toml_syntax": ("TOML syntax error", sub("lam = [0.3, 2.0, 6.0]", "lam = [0.3, 2.0")),
    "duplicate_values": ("[grid].lam: duplicate values", sub("lam = [0.3, 2.0, 6.0]", "lam = [0.5, 2.0, 0.5]")),
    "theta_in_degrees": (
        "[grid].theta: must be in [-pi, pi] (radians)",
        sub("theta = [0.0, 0.2]", "theta = [0.0, 10.0]"),
    ),
    "zero_C": ("[grid].C: must be > 0, got 0.0", sub("C = 1.1111111111111112", "C = 0.0")),
    "negative_lam": ("[grid].lam: must be >= 0", sub("lam = [0.3, 2.0, 6.0]", "lam = [-0.3, 2.0]")),
    "bad_device": ("[run].device: 'gpu' is not one of", sub("[run]", '[run]\ndevice = "gpu"')),
    "zero_systems_per_batch": (
        "[run].systems_per_batch: must be >= 1, got 0",
        sub("systems_per_batch = 4", "systems_per_batch = 0"),
    ),
    "unknown_run_key": ("[run].workers: unknown key", sub("[run]", "[run]\nworkers = 2")),
    "both_save_keys": (
        "[fixed].save_interval: give exactly one of save_interval",
        sub("save_interval = 1.0", "save_interval = 1.0\nsave_every = 20"),
    ),
    "grid_not_table": ("[grid]: must be a table, got int", "grid = 5\n" + BASE[BASE.index("[fixed]") :]),
    "snapshot_interval_mismatch": (
        "[fixed].snapshot_interval: 2.5 must be a whole multiple of save_interval",
        sub("relax_iterations = 500", "relax_iterations = 500\nsnapshot_interval = 2.5"),
    ),
    "too_many_agents": ("[grid].N: 1200 agents per system exceed the limit of 1024", sub("N = 5", "N = [600]")),
    "fast_math_string": (
        "[run].fast_math: must be true or false, got a string",
        sub("[run]", '[run]\nfast_math = "yes"'),
    ),
    "missing_fixed": ("[fixed]: missing table", BASE[: BASE.index("[fixed]")] + BASE[BASE.index("[run]") :]),
    "negative_beta": ("[fixed].beta: must be > 0, got -5.0", sub("beta = 5.0", "beta = -5.0")),
    "negative_relax": (
        "[fixed].relax_iterations: must be >= 0, got -1",
        sub("relax_iterations = 500", "relax_iterations = -1"),
    ),
    "N_B_zero": ("[grid].N_B: must be >= 1, got 0", sub("N = 5", "N = 5\nN_B = [0]")),
    "name_not_string": ("name: must be a string, got int", sub('name = "tiny"', "name = 3")),
}

if __name__ == "__main__":
    (HERE / "bad").mkdir(exist_ok=True)
    for k, (name, (fragment, text)) in enumerate(CASES.items()):
        (HERE / "bad" / f"{k:02d}_{name}.toml").write_text(f"# expect: {fragment}\n{text}")
    print(len(CASES), "files")
