"""fadi-mj from Python: run a scenario with a changed gain, compare two gains, a small sweep,
and a plot. Run it with ``python examples/quickstart.py`` (a few seconds; the first run on a
machine also compiles the loops, about a minute). The notebook ``quickstart.ipynb`` holds the
same steps.
"""

import fadi_mj


def main() -> None:
    # 1. The paper's example 1 with a larger first gain (k_1 = 4 instead of 2), 5 s.
    sc = fadi_mj.load("numerical", overrides={"controller.k[0]": 4.0, "horizon": 5.0})
    r = fadi_mj.run(sc)
    print(f"k1 = 4: {r.meta['status']}, |e| at 2 s = {abs(r.x[r.time.searchsorted(2.0), 0]):.4f}")

    # 2. Two gains side by side: the error at t = 1, 2 s and the RMS over [2 s, end].
    for k1 in (2.0, 4.0):
        s = fadi_mj.summary_metrics(fadi_mj.run(sc, {"controller.k[0]": k1}))
        print(f"k1 = {k1:g}: |e|(1 s) = {s['abs_error_at']['1']:.4f}, "
              f"|e|(2 s) = {s['abs_error_at']['2']:.4f}, rms [2, 5] s = {s['rms_error']:.3g}")

    # 3. A small sweep over eps in parallel processes, one row per point.
    sw = fadi_mj.sweep("numerical", grid={"controller.eps": [0.0005, 0.001, 0.002]},
                       sets={"horizon": 3.0}, jobs=2)
    for row in sw.rows:
        print(f"eps = {row['controller.eps']:g}: {row['status']}, rms error {row['rms_error']:.3g}")

    # 4. A diverged run is an exception that carries every step up to the divergence.
    try:
        fadi_mj.run("numerical", {"horizon": 1.5, "controller.reading": "virtual"})
    except fadi_mj.Diverged as exc:
        print(f"virtual reading: {exc.message.split(';')[0]} ({exc.result.t.shape[0]} samples)")

    # 5. Labelled columns, and a figure (pandas and matplotlib are optional).
    print(dict(zip(r.labels()["x"], r.units()["x"], strict=True)))
    try:
        import matplotlib

        matplotlib.use("Agg")
        r.plot().savefig("quickstart.png", dpi=100)
        print("wrote quickstart.png")
    except ImportError:
        print('plots need matplotlib: pip install "fadi-mj[plots]"')


if __name__ == "__main__":  # a sweep's worker processes import this file: guard the work
    main()
