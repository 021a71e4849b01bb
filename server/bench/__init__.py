"""Benchmarks and experiments, each a module with one `run_*` function that returns JSON-ready
results (`extremcontrol bench ...`, `extremcontrol experiment ...`)."""
