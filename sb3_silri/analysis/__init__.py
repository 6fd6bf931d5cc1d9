"""What the benchmark scripts and the tests share: run names and the grid's runs (:mod:`.grid`), the metrics readers
and statistics (:mod:`.metrics`), the result tables and figures (:mod:`.tables`), the per-state constraint rollout
(:mod:`.constraint`) and the FetchPush human-in-the-loop experiment (:mod:`.hil_push`). The scripts in
``benchmarks/`` are command lines over these."""
