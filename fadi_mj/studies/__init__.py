"""The studies built on runs: sweeps (:mod:`.sweep`), comparisons (:mod:`.compare`), the
reproduction report (:mod:`.report`, :mod:`.report_mimo`) and the benchmark (:mod:`.bench`)."""
