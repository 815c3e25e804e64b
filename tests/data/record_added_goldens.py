"""Record tests/data/goldens_added.json and goldens_added.npz: goldens of the shipped cases that
tests/data/goldens.json lacks (the variants and scenarios added after it was recorded).

    python tests/data/record_added_goldens.py

Recorded from the pure-Python path of the commit named in the file. Until then these cases were
checked only compiled against uncompiled in one run; the suite of the commit before
(d30ad97, with the compiled path of every case) passed, so the compiled path gave these same
arrays. With a golden each, the suite compiles one case per loop module it needs and checks
every other case on the Python path (tests/test_numerics.py).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from tests.golden_cases import digest, sample_rows  # noqa: E402


def main() -> None:
    (HERE / "goldens_added.json").write_text('{"cases": {}}\n')  # what the tests read
    from fadi_mj.runner import run_scenario
    from fadi_mj.scenario import load
    from tests.test_numerics import CASES

    recorded = json.loads((HERE / "goldens.json").read_text())["cases"]
    goldens, samples = {}, {}
    for cid, name, sets in CASES:
        if cid in recorded:
            continue
        res = run_scenario(load(name, sets), kernel="python")
        arrays = res.arrays()
        rows = res.t.shape[0]
        keep = sample_rows(rows)
        names = sorted(arrays)
        goldens[cid] = {"scenario": name, "overrides": sets, "status": res.meta["status"],
                        "message": res.meta["message"], "rows": rows,
                        "digests": {k: digest(v) for k, v in arrays.items()},
                        "sample_rows": keep,
                        "sample_columns": {k: int(arrays[k].shape[1]) for k in names}}
        samples[cid] = np.hstack([np.asarray(arrays[k])[keep] for k in names])
        print(f"{cid}: {res.meta['status']} rows={rows}", flush=True)
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                            cwd=HERE).stdout.strip()
    lines = [f" {json.dumps(k)}: {json.dumps(v, sort_keys=True)}" for k, v in goldens.items()]
    (HERE / "goldens_added.json").write_text(
        f'{{"commit": {json.dumps(commit)}, "cases": {{\n' + ",\n".join(lines) + "\n}}\n")
    np.savez_compressed(HERE / "goldens_added.npz", **samples)


if __name__ == "__main__":
    main()
