"""Execute campaigns on dask.distributed: batches of runs per task, one Parquet part per
finished batch, and a rerun that resumes by skipping the batches already on disk.

Layout of a campaign's output folder::

    OUT/manifest.json          campaign file sha256, seed, batch size (a rerun must match)
    OUT/parts/part-000042.parquet   runs 42*batch .. 43*batch - 1, written when that batch finished
    OUT/results.parquet        every part, sorted by run (rewritten at the end of each command)

A part is written to a temporary name and renamed, so a killed client leaves only whole
parts; a part whose runs are not exactly its batch's (say, an earlier, shorter --runs) is
flown again.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from hexagen import __version__
from hexagen.verify.campaign.montecarlo import Campaign, columns, fly_batch, loop_for

NO_WORKER_TIMEOUT_S = 60.0
"""s without a single worker after which a campaign gives up (tasks would wait forever)."""


class RunnerError(RuntimeError):
    """The campaign could not finish (a worker died, a flight raised, the output folder clashes)."""


@dataclass
class Job:
    campaign: Campaign
    runs: int
    out: Path

    def batches(self) -> list[list[int]]:
        b = self.campaign.batch
        return [list(range(i, min(i + b, self.runs))) for i in range(0, self.runs, b)]

    def part(self, index: int) -> Path:
        return self.out / "parts" / f"part-{index:06d}.parquet"


def schema(c: Campaign) -> pa.Schema:
    types = {"run": pa.int64(), "gust_seed": pa.int64(), "noise_seed": pa.int64(), "diverged": pa.bool_(),
             "success": pa.bool_(), "failure": pa.string(), "delay": pa.int64()}
    return pa.schema([(n, types.get(n, pa.float64())) for n in columns(c)])


def to_table(c: Campaign, rows: list[dict]) -> pa.Table:
    sch = schema(c)
    return pa.Table.from_pylist([{n: (int(r[n]) if sch.field(n).type == pa.int64() else r[n]) for n in sch.names}
                                 for r in rows], schema=sch)


def _manifest(job: Job) -> dict:
    c = job.campaign
    return {"campaign": c.path, "campaign_sha256": c.sha256, "seed": c.seed, "batch": c.batch,
            "overrides": c.overrides, "hexagen": __version__}


def prepare(job: Job) -> list[int]:
    """Check or write OUT/manifest.json; return the indices of the batches still to fly."""
    job.out.mkdir(parents=True, exist_ok=True)
    (job.out / "parts").mkdir(exist_ok=True)
    man = job.out / "manifest.json"
    want = _manifest(job)
    if man.exists():
        have = json.loads(man.read_text())
        for k in ("campaign_sha256", "seed", "batch", "overrides"):
            if have.get(k) != want[k]:
                raise RunnerError(f"{job.out}: manifest.json: holds a campaign with another {k} "
                                  f"({have.get(k)!r}, not {want[k]!r}); use another --out or delete it")
    else:
        tmp = man.with_suffix(".tmp")
        tmp.write_text(json.dumps(want, indent=2) + "\n")
        tmp.replace(man)
    todo = []
    for i, runs in enumerate(job.batches()):
        part = job.part(i)
        if part.exists():
            try:
                done = pq.read_table(part, columns=["run"]).column("run").to_pylist()
            except (OSError, pa.ArrowException):
                done = None
            if done == runs:
                continue
        todo.append(i)
    return todo


def write_part(job: Job, index: int, rows: list[dict]) -> None:
    path = job.part(index)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    pq.write_table(to_table(job.campaign, rows), tmp)
    os.replace(tmp, path)


def results(job: Job) -> pa.Table:
    """Every run 0..runs-1 from the parts, sorted by run; raises if any is missing or doubled."""
    tables = [pq.read_table(job.part(i)) for i in range(len(job.batches())) if job.part(i).exists()]
    table = pa.concat_tables(tables) if tables else to_table(job.campaign, [])
    table = table.filter(pc.less(table.column("run"), job.runs)).sort_by("run")
    runs = table.column("run").to_pylist()
    if runs != list(range(job.runs)):
        raise RunnerError(f"{job.out}: parts hold {len(runs)} rows for {job.runs} runs (missing or duplicated runs)")
    return table


def write_results(job: Job) -> Path:
    table = results(job)
    path = job.out / "results.parquet"
    tmp = path.with_name(f".results.tmp{os.getpid()}")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path


@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None):
    """A client of `scheduler` (an existing cluster, used unchanged), else of a new local
    cluster: one single-threaded worker process per core (or `workers`)."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        client = Client(scheduler, timeout="30s")
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.ERROR)
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def _progress(total: int, desc: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="flight", disable=not enabled, file=sys.stderr,
                dynamic_ncols=True, smoothing=0.1)


def execute(jobs: list[Job], client=None, progress: bool = True, warm: bool = True, batch_fn=fly_batch) -> dict:
    """Fly every batch still missing in `jobs` on `client` (None: in this process, no Dask),
    writing each part as its batch finishes. Returns {"flown": flights, "seconds": wall time}.
    `batch_fn(campaign, runs) -> rows` flies one batch (the tests swap in one whose worker dies)."""
    todo = [(j, i) for j in jobs for i in prepare(j)]
    total = sum(len(j.batches()[i]) for j, i in todo)
    if not todo:
        return {"flown": 0, "seconds": 0.0}
    if warm:  # build the loops here once, so local workers find them in the build cache
        for j in {(j.campaign.airframe.sha256, j.campaign.q_scale): j for j, _ in todo}.values():
            loop_for(j.campaign)
    t0 = time.perf_counter()
    bar = _progress(total, jobs[0].campaign.name if len(jobs) == 1 else f"{len(jobs)} campaigns", progress)
    try:
        if client is None:
            for j, i in todo:
                write_part(j, i, batch_fn(j.campaign, j.batches()[i]))
                bar.update(len(j.batches()[i]))
        else:
            _execute_dask(client, todo, bar, batch_fn)
    finally:
        bar.close()
    return {"flown": total, "seconds": time.perf_counter() - t0}


def _execute_dask(client, todo, bar, batch_fn) -> None:
    from dask.distributed import wait

    try:
        from distributed.scheduler import KilledWorker
    except ImportError:  # pragma: no cover - older distributed
        from distributed import KilledWorker
    futures = {}
    scattered = {}
    for j, i in todo:
        key = id(j.campaign)
        if key not in scattered:
            scattered[key] = client.scatter(j.campaign, broadcast=True, hash=False)
        fut = client.submit(batch_fn, scattered[key], j.batches()[i], pure=False, key=f"hexagen-batch-{i}-{id(j)}-"
                                                                                        f"{os.getpid()}")
        futures[fut] = (j, i)
    pending = set(futures)
    lonely_since = None
    try:
        while pending:
            try:
                done, pending = wait(pending, timeout=2, return_when="FIRST_COMPLETED")
            except TimeoutError:
                done = set()
            if not done:
                # a cluster left without workers never fails a task by itself: say so and stop
                if client.scheduler_info().get("workers"):
                    lonely_since = None
                elif lonely_since is None:
                    lonely_since = time.monotonic()
                elif time.monotonic() - lonely_since > NO_WORKER_TIMEOUT_S:
                    raise RunnerError(f"the cluster has had no workers for {NO_WORKER_TIMEOUT_S:.0f} s; the finished "
                                      f"batches are kept: rerun the same command to resume")
                continue
            for fut in done:
                j, i = futures[fut]
                runs = j.batches()[i]
                try:
                    rows = fut.result()
                except KilledWorker as exc:
                    raise RunnerError(f"workers died while flying runs {runs[0]}-{runs[-1]} of {j.out} ({exc}); "
                                      f"the finished batches are kept: rerun the same command to resume") from None
                except Exception as exc:  # a flight raised on a worker: report it, keep what is done
                    raise RunnerError(f"runs {runs[0]}-{runs[-1]} of {j.out} failed on a worker: "
                                      f"{type(exc).__name__}: {exc}; the finished batches are kept") from None
                write_part(j, i, rows)
                bar.update(len(runs))
    finally:
        for fut in futures:
            fut.cancel()
