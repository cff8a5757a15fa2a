"""The oracle: float64 references the generated C is checked against, written from the mathematics.

Owns the independent float64 law (`reference`: one gain matrix on the rotated world-frame error,
the mixer's priority as linear programs, the integral action from the augmented chains and the
documented anti-windup rules) and the same law as one CasADi expression (`casadi_law`, for the
benchmark against CasADi's own C).

What it takes from the code under test, and nothing else: the design model's feedback
linearisation (`hexagen.model.design_model`, with the airframe it reads, `hexagen.model.airframe`,
and the state and subsystem names of `hexagen.model.vocabulary`), and the Design's numbers
(gains, limits, allocation), handed in as arguments. It may import `hexagen.model` only: never
`hexagen.codegen`, the templates, the generated C or another part of `hexagen.verify`
(tests/test_layers.py keeps it so).
"""
