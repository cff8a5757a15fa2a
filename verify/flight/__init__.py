"""Closed-loop flight: the generated C, compiled, flying the compiled truth plant.

Owns the truth plant's compiled form (`plant`), the closed loop and its C driver (`loop`,
`driver/`), the ctypes bindings of the generated structs (`cbind`), wind and gusts (`wind`), the
scenarios and their file (`scenarios`, `scenarios.toml`: a new scenario goes there), the metrics
and the judge (`metrics`), one flight and the scenario table (`fly`), and the figures (`plots`).

May import `hexagen.model`, `hexagen.codegen` (to design and render the C it flies) and
`hexagen.verify.build`; not the oracle, campaigns, the target or PX4.
"""
