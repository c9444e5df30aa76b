"""Real-time settings: validated with a reason, applied to the calling thread, refusals warned."""

from __future__ import annotations

import os
import threading

import pytest
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter

from cdam_control.controller_node import ControllerNode
from cdam_control.timing import PeriodicLoop, Realtime, request_cpu_latency
from test.rosutil import RETUNED, ros_session


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"thread_priority": 100}, r"thread_priority: 0 \(normal scheduling\) or 1 to 99"),
        ({"thread_priority": -1}, "thread_priority"),
        ({"cpu_affinity": (os.cpu_count() or 1,)}, "cpu_affinity: distinct CPUs of 0 to"),
        ({"cpu_affinity": (0, 0)}, "cpu_affinity: distinct CPUs"),
        ({"cpu_dma_latency": -2}, r"cpu_dma_latency: -1 \(no request\) or 0 to"),
        ({"cpu_dma_latency": True}, "cpu_dma_latency"),
    ],
)
def test_settings_are_refused_with_a_reason(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Realtime(**kwargs)


def in_thread(fn):
    out: list = []
    t = threading.Thread(target=lambda: out.append(fn()))
    t.start()
    t.join()
    return out[0]


def test_affinity_and_priority_apply_to_the_calling_thread_only() -> None:
    before = os.sched_getaffinity(0)

    def run() -> tuple:
        warnings = Realtime(thread_priority=10, cpu_affinity=(0,)).apply()
        return warnings, os.sched_getaffinity(0), os.sched_getscheduler(0)

    warnings, cpus, policy = in_thread(run)
    assert cpus == {0}
    if warnings:  # no permission here: a clear warning, normal scheduling
        assert any("thread_priority 10 (SCHED_FIFO) refused" in w for w in warnings)
        assert policy == os.SCHED_OTHER
    else:
        assert policy == os.SCHED_FIFO
    assert os.sched_getaffinity(0) == before and os.sched_getscheduler(0) == os.SCHED_OTHER


def test_loop_thread_runs_its_setup_first() -> None:
    seen: list = []
    loop = PeriodicLoop(
        0.001, lambda: seen.append(os.sched_getaffinity(0)), "t", lambda: Realtime(cpu_affinity=(0,)).apply()
    )
    loop.start()
    while len(seen) < 3:
        pass
    loop.stop()
    assert seen[0] == {0}


def test_controller_node_refuses_bad_settings_and_applies_good_ones() -> None:
    with ros_session() as (ctx, _):
        with pytest.raises(ParameterException):
            ControllerNode(context=ctx, cli_args=RETUNED, parameter_overrides=[Parameter("thread_priority", value=150)])
        with pytest.raises(ValueError, match="cpu_affinity"):
            ControllerNode(context=ctx, cli_args=RETUNED, parameter_overrides=[Parameter("cpu_affinity", value=[64])])

        def make() -> set:
            ControllerNode(context=ctx, cli_args=RETUNED, parameter_overrides=[Parameter("cpu_affinity", value=[0])])
            return os.sched_getaffinity(0)

        assert in_thread(make) == {0}


def test_cpu_latency_request_is_written_once_and_held_open(tmp_path) -> None:
    qos = tmp_path / "cpu_dma_latency"
    qos.write_bytes(b"")
    assert request_cpu_latency(0, str(qos)) == ""
    assert qos.read_bytes() == (0).to_bytes(4, "little", signed=True)
    qos.write_bytes(b"")
    assert request_cpu_latency(0, str(qos)) == ""  # the same request again: nothing more written
    assert qos.read_bytes() == b""
    assert request_cpu_latency(20, str(qos)) == ""  # another value: a request of its own
    assert qos.read_bytes() == (20).to_bytes(4, "little", signed=True)


def test_cpu_latency_request_refused_is_a_warning(tmp_path) -> None:
    w = request_cpu_latency(0, str(tmp_path / "missing" / "cpu_dma_latency"))
    assert w.startswith("cpu_dma_latency 0 refused (No such file or directory")
