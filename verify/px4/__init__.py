"""hexagen inside PX4: install the generated module into a PX4 tree, fly it in SIH, judge the ULog.

Owns the install into a PX4 tree, the SITL build and flights, and their analysis with pyulog
(`sitl`), and the test-only reference module (`hexa_sitl_reference/`).

May import `hexagen.model`, `hexagen.codegen`, `hexagen.verify.build` and `hexagen.verify.flight`
(the generated folder of an airframe); not the oracle, campaigns or the target.
"""
