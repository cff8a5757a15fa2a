"""Monte-Carlo campaigns and the design study, on dask.distributed.

Owns campaign files and their draws (`montecarlo`: a new uncertain parameter goes there; shipped
files in `campaigns/`), their execution in batches with resume (`runner`), the report with its
intervals and figures (`report`) and the γ / Q sweep (`study`).

May import `hexagen.model`, `hexagen.codegen`, `hexagen.verify.build` and `hexagen.verify.flight`
(each run is one flight); not the oracle, the target or PX4.
"""
