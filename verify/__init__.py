"""hexagen's proof stage: the generated C compiled, compared and flown against a truth plant.

One subpackage per concern, each saying in its docstring what it owns and what it may import
(tests/test_layers.py enforces the directions):

- `oracle`: float64 references written from the mathematics, what the C is checked against;
- `flight`: the generated C in closed loop with the compiled truth plant, scenarios, metrics;
- `campaign`: Monte-Carlo campaigns on dask.distributed and the γ / Q study;
- `target`: the C on the Cortex-M4F under QEMU, the benchmarks and the README's target figures;
- `px4`: the module inside a PX4 tree, flown in PX4's SIH and judged from its ULog.

Beside them: `build` (C compiled into a content-addressed cache, used by all of them) and
`mutation` (the mutation gate over `mutations.toml`). The command line is hexagen's
`__main__.py`.
"""
