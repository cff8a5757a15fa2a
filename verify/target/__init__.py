"""The generated C on its target and its figures: Cortex-M4F under qemu-system-arm, benchmarks.

Owns the bare-metal build and run under QEMU (`qemu`, with the start-up file, linker script and
drivers beside it: `startup.c`, `mps2_an386.ld`, `equivalence.c`, `bench.c`), the benchmarks that
print figures (`bench`), the README's deterministic target figures (`report`) and the fuzz driver
(`fuzz/`).

May import `hexagen.model`, `hexagen.codegen`, `hexagen.verify.build`, the oracle (CasADi's law,
for the comparison), `hexagen.verify.flight` and `hexagen.verify.campaign` (flight and campaign
throughput); not PX4.
"""
