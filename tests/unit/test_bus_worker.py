"""The robot's bus worker thread (zodiaq_fw/hal.py ThreadBusWorker): order, results, errors."""

from __future__ import annotations

import asyncio
import threading

import pytest

from zodiaq_fw.hal import ThreadBusWorker


def test_jobs_run_in_order_in_one_other_thread_and_return_their_results() -> None:
    worker = ThreadBusWorker("test")
    seen: list[tuple[int, str]] = []

    def job(n: int) -> int:
        seen.append((n, threading.current_thread().name))
        return n * n

    async def main() -> list[int]:
        return list(await asyncio.gather(*(worker.call(job, n) for n in range(50))))

    try:
        assert asyncio.run(main()) == [n * n for n in range(50)]
    finally:
        worker.close()
    assert [n for n, _ in seen] == list(range(50)), "jobs ran out of order"
    names = {name for _, name in seen}
    assert names == {"test"}, f"want every job in the worker thread 'test', got {names}"


def test_an_error_reaches_the_caller_and_the_worker_goes_on() -> None:
    worker = ThreadBusWorker("test")

    def fail() -> None:
        raise OSError(121, "Remote I/O error")

    async def main() -> int:
        with pytest.raises(OSError, match="Remote I/O"):
            await worker.call(fail)
        return await worker.call(int, "7")

    try:
        assert asyncio.run(main()) == 7
    finally:
        worker.close()


def test_a_cancelled_caller_leaves_its_job_to_run_and_the_next_caller_served() -> None:
    worker = ThreadBusWorker("test")
    release = threading.Event()
    done: list[str] = []

    def slow() -> None:
        release.wait(5.0)
        done.append("slow")

    async def main() -> str:
        task = asyncio.ensure_future(worker.call(slow))
        await asyncio.sleep(0.01)
        task.cancel()
        release.set()
        with pytest.raises(asyncio.CancelledError):
            await task
        return await worker.call(str, "next")

    try:
        assert asyncio.run(main()) == "next"
    finally:
        worker.close()
    assert done == ["slow"], "a queued job must still run when its caller is cancelled"


def test_close_runs_what_is_queued_and_is_idempotent() -> None:
    worker = ThreadBusWorker("test")
    done: list[int] = []

    async def main() -> None:
        await worker.call(done.append, 1)

    asyncio.run(main())
    worker.close()
    worker.close()
    assert done == [1]
