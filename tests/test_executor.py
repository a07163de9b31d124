"""Executors: results in order or as they finish, a killed worker's task retried, one-line errors."""

from __future__ import annotations

import os
import socket
import sys

import pytest

from dvs_sim.errors import DataError
from toolchain.cli import main
from toolchain.errors import ToolchainError
from toolchain.executor import LocalExecutor, RayExecutor, check_reachable

ray_group = pytest.mark.xdist_group("ray")


def square(x: int) -> int:
    return x * x


def die_once(marker: str, victim: int):
    """A task function whose worker process dies the first time it reaches `victim` (the marker
    file says it already did): what a node lost mid-task looks like to the executor."""
    def run(x: int) -> int:
        if x == victim and not os.path.exists(marker):
            open(marker, "w").close()
            os._exit(1)
        return x * x
    return run


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("workers", [1, 2])
def test_local_results_come_in_order_or_as_finished(workers):
    executor = LocalExecutor(workers=workers)
    assert list(executor.map(square, range(7), progress=False)) == [x * x for x in range(7)]
    pairs = list(executor.map_unordered(square, list(range(7)), progress=False))
    assert sorted(pairs) == [(x, x * x) for x in range(7)]


@ray_group
def test_ray_results_come_in_order_or_as_finished(ray_cluster):
    items = list(range(23))                       # more than the window of 2 tasks per CPU
    with RayExecutor() as executor:
        # a function of this test module travels by value (workers cannot import tests/)
        assert list(executor.map(lambda x: x * x, items, progress=False)) == [x * x for x in items]
        pairs = list(executor.map_unordered(lambda x: x * x, items, progress=False))
    assert sorted(pairs) == [(x, x * x) for x in items]


@ray_group
def test_a_worker_that_cannot_load_the_task_is_one_line(ray_cluster):
    with RayExecutor() as executor, pytest.raises(ToolchainError, match="No module named 'test_executor'.*every node"):
        list(executor.map(square, [1], progress=False))   # pickled by reference to a module workers lack


@ray_group
def test_a_killed_workers_task_is_retried(ray_cluster, tmp_path):
    marker = tmp_path / "died"
    with RayExecutor() as executor:
        results = list(executor.map(die_once(str(marker), 3), list(range(6)), progress=False))
    assert marker.exists()                        # the worker did die on item 3 ...
    assert results == [x * x for x in range(6)]   # ... and its task ran again


@ray_group
def test_a_tasks_own_error_comes_back_as_it_was_raised(ray_cluster):
    def bad(x):
        raise DataError(f"sample {x} is broken")

    with RayExecutor() as executor, pytest.raises(DataError, match="^sample 0 is broken$"):
        list(executor.map(bad, [0], progress=False))


def test_unreachable_address_is_one_line_and_fast(capsys, tmp_path):
    address = f"127.0.0.1:{free_port()}"          # nothing listens there
    with pytest.raises(ToolchainError, match=f"--ray-address {address}: no Ray cluster answers there"):
        check_reachable(address, timeout_s=2)
    with pytest.raises(ToolchainError, match="expected HOST:PORT"):
        check_reachable("headnode")
    assert main(["data", "generate", "--h5", str(tmp_path / "d.h5"), "--samples", "3", "--executor", "ray",
                 "--ray-address", address]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"snn-deploy data: error: --ray-address {address}: no Ray cluster answers there (")
    assert "\n" not in err and not (tmp_path / "d.h5").exists()


def test_missing_ray_is_one_line(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)          # `import ray` now fails as if not installed
    assert main(["data", "generate", "--h5", str(tmp_path / "d.h5"), "--samples", "3", "--executor", "ray"]) == 1
    assert capsys.readouterr().err.strip() == \
        "snn-deploy data: error: Ray is not installed: pip install 'snn-deploy[ray]'"


@pytest.mark.parametrize("args, message", [
    (["--workers", "0"], "--workers must be >= 1"),
    (["--ray-address", "127.0.0.1:1"], "--ray-address needs --executor ray"),
    (["--executor", "ray", "--ray-address", "127.0.0.1:1", "--workers", "2"], "drop --workers"),
])
def test_contradictory_executor_options_are_named(args, message, capsys, tmp_path):
    assert main(["data", "generate", "--h5", str(tmp_path / "d.h5"), "--samples", "3", *args]) == 1
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
