"""Record tests/data/goldens.json and goldens.npz from the code as it is (run once, on main).

    python tests/data/record_goldens.py

Recorded on the commit before the numerics were rewritten (issue 12), from the pure-Python
reference path; the compiled kernel of that commit is run too, and each case notes whether it
gave the same arrays (``compiled_equal``; null where the kernel did not cover the case). This
script is the record of how: it runs against that commit's API (``git checkout`` the commit
in goldens.json to rerun it), not today's.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from tests.golden_cases import cases, digest, sample_rows  # noqa: E402


def main() -> None:
    from fadi_mj.runner import run_scenario
    from fadi_mj.scenario import builtin_names, load

    scen = {}
    for name in builtin_names():
        sc = load(name)
        kind = sc.data["system"]["kind"]
        scen[name] = (kind, sc.n, ("analytic", "mujoco") if kind == "arm" else ("analytic",))
    goldens = {}
    samples = {}
    for cid, name, sets in cases(scen):
        sc = load(name, sets)
        res = run_scenario(sc, kernel="python")
        arrays = res.arrays()
        rows = res.t.shape[0]
        keep = sample_rows(rows)
        entry = {"scenario": name, "overrides": sets, "status": res.meta["status"],
                 "message": res.meta["message"], "rows": rows,
                 "digests": {k: digest(v) for k, v in arrays.items()},
                 "sample_rows": keep}
        names = sorted(arrays)
        entry["sample_columns"] = {k: int(arrays[k].shape[1]) for k in names}
        samples[cid] = np.hstack([np.asarray(arrays[k])[keep] for k in names])
        comp = run_scenario(sc, kernel="auto")
        entry["compiled_equal"] = (None if comp.meta["kernel"] != "compiled" else all(
            digest(v) == entry["digests"][k] for k, v in comp.arrays().items()))
        goldens[cid] = entry
        print(f"{cid}: {entry['status']} rows={rows} compiled_equal={entry['compiled_equal']}",
              flush=True)
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                            cwd=HERE).stdout.strip()
    lines = [f" {json.dumps(k)}: {json.dumps(v, sort_keys=True)}" for k, v in goldens.items()]
    (HERE / "goldens.json").write_text(
        f'{{"commit": {json.dumps(commit)}, "cases": {{\n' + ",\n".join(lines) + "\n}}\n")
    np.savez_compressed(HERE / "goldens.npz", **samples)


if __name__ == "__main__":
    main()
