"""Real-time settings: validated with a reason, applied to the calling thread, refusals warned."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter

from cdam_common.timing import PeriodicLoop, Realtime, request_cpu_latency
from cdam_control.controller_node import ControllerNode
from test.rosutil import RETUNED, ros_session, start_until_running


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
        warnings = Realtime(thread_priority=10, cpu_affinity=(0,)).apply_thread()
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
        0.001, lambda: seen.append(os.sched_getaffinity(0)), "t", lambda: Realtime(cpu_affinity=(0,)).apply_thread()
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
        # built inside another program (a test, a composed process): nothing of the profile is applied
        before = os.sched_getscheduler(0), os.sched_getaffinity(0), _locked_kb(os.getpid())
        node = ControllerNode(context=ctx, cli_args=RETUNED, parameter_overrides=[Parameter("cpu_affinity", value=[0])])
        assert node.realtime.cpu_affinity == (0,) and node.realtime.thread_priority == 50
        unset = ControllerNode(context=ctx, cli_args=RETUNED)  # declared by type: no CPU list given
        assert unset.realtime.cpu_affinity == () and unset.realtime.cpu_dma_latency == 0
        assert (os.sched_getscheduler(0), os.sched_getaffinity(0), _locked_kb(os.getpid())) == before


def _locked_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmLck:"):
            return int(line.split()[1])
    return 0


@pytest.mark.parametrize("exe", ["controller_node", "sim_rig"])
def test_the_executables_run_the_real_time_profile_by_default(exe: str) -> None:
    """As shipped (no real-time parameter given): SCHED_FIFO 50 for the thread that ticks, the
    memory locked, the PM QoS request held; each refusal one warning that says how to grant it."""
    from test.test_executables import _env, command

    args = ["--ros-args", "--params-file", RETUNED[-1]] if exe == "controller_node" else []
    proc, out = start_until_running([*command(exe), *args], _env())
    try:
        threads = [int(t) for t in os.listdir(f"/proc/{proc.pid}/task")]
        fifo = [t for t in threads if os.sched_getscheduler(t) == os.SCHED_FIFO]
        if "thread_priority 50 (SCHED_FIFO) refused" in out:
            assert "ulimit -r 99" in out and not fifo
        else:
            # every thread: DDS's receive threads carry the loop's messages (as `chrt -f 50` would run it)
            assert set(fifo) == set(threads) and all(os.sched_getparam(t).sched_priority == 50 for t in fifo)
            if exe == "controller_node":
                assert proc.pid in fifo  # the executor's thread: it runs the ticks
        if "lock_memory refused" in out:
            assert "ulimit -l unlimited" in out
        else:
            assert _locked_kb(proc.pid) > 0
        assert "cpu_dma_latency 0 refused" in out or os.path.exists("/dev/cpu_dma_latency")
    finally:
        proc.send_signal(signal.SIGINT)
        rest = proc.communicate(timeout=30)[0]
    assert proc.returncode == 0 and "Traceback" not in rest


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


def test_a_loop_thread_carries_its_name_where_the_kernel_shows_it() -> None:
    seen: list[str] = []
    done = threading.Event()

    def once() -> None:
        seen.append(Path(f"/proc/self/task/{threading.get_native_id()}/comm").read_text().strip())
        done.set()

    loop = PeriodicLoop(0.01, once, "c610-loop")
    loop.start()
    assert done.wait(5.0)
    loop.stop()
    assert seen[0] == "c610-loop"


def test_the_node_clock_reads_the_system_clock_and_follows_simulated_time() -> None:
    from rclpy.node import Node
    from rclpy.time import Time

    from cdam_common.node import NodeClock

    with ros_session() as (ctx, _):
        node = Node("clock_probe", context=ctx)
        now = NodeClock(node)
        assert abs(now() - time.time_ns()) < 50_000_000
        clock = node.get_clock()
        clock._set_ros_time_is_active(True)  # simulated time, as use_sim_time gives it
        clock.set_ros_time_override(Time(nanoseconds=1_234_000_000, clock_type=clock.clock_type))
        assert now() == 1_234_000_000
        clock._set_ros_time_is_active(False)
        assert abs(now() - time.time_ns()) < 50_000_000
        node.destroy_node()


def _blocking_write() -> tuple[threading.Event, threading.Event, list[bytes], object]:
    """A write that blocks (as FastDDS's does while it sets up a reader that joined) until
    `release`, recording what it was given; `entered` is set once it blocks."""
    entered, release = threading.Event(), threading.Event()
    written: list[bytes] = []

    def write(publisher: object, raw: bytes, message: object) -> str:
        entered.set()
        assert release.wait(10.0)
        written.append(raw)
        return ""

    return entered, release, written, write


@pytest.mark.parametrize("queued", [True, False])
def test_a_writer_publishes_through_rcl_what_rclpy_would(queued: bool) -> None:
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from cdam_common.node import SENSOR_QOS, Writer, set_stamp
    from test.rosutil import Probe, spin_until, wait_for_subscribers

    with ros_session() as (ctx, executor):
        node = Node("writer_probe", context=ctx)
        executor.add_node(node)
        writer = Writer(node, queued=queued)
        pub = writer.publisher(JointState, "written", SENSOR_QOS)
        got = Probe(ctx, executor).record(JointState, "written")
        assert wait_for_subscribers(executor, node, "written") and pub.get_subscription_count() == 1
        for i in range(5):
            m = JointState(name=["joint1"], position=[0.1 * i])
            set_stamp(m.header.stamp, 1_000_000 * (i + 1))
            pub.publish(m)  # a message: serialized here
        assert spin_until(executor, lambda: len(got) == 5, 500)
        assert [m.position[0] for m in got] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
        assert [m.header.stamp.nanosec for m in got] == [1_000_000 * (i + 1) for i in range(5)]
        assert (writer.dropped, writer.errors) == (0, 0)
        writer.close()


def test_a_blocked_write_holds_up_the_writers_thread_only_and_what_it_held_goes_out_after() -> None:
    from rclpy.node import Node
    from std_msgs.msg import Int32

    from cdam_common.node import Writer

    entered, release, written, write = _blocking_write()
    with ros_session() as (ctx, _):
        node = Node("writer_probe", context=ctx)
        writer = Writer(node, queued=True, depth=10, write=write)
        pub = writer.publisher(Int32, "held", 10)
        pub.publish(b"0")
        assert entered.wait(5.0)  # the writer's thread is in the write, and stays there
        for i in range(1, 50):  # the caller is not held up: each returns at once
            pub.publish(str(i).encode())
        assert writer.pending == 10 and writer.dropped == 39 and not written
        release.set()
        writer.close(5.0)
        assert written == [b"0", *(str(i).encode() for i in range(40, 50))]  # in order, the oldest dropped
        node.destroy_node()


def test_a_backlog_goes_out_paced_and_a_steady_stream_does_not_wait() -> None:
    from rclpy.node import Node
    from std_msgs.msg import Int32

    from cdam_common.node import Writer

    entered, release, written, write = _blocking_write()
    pauses: list[float] = []
    with ros_session() as (ctx, _):
        node = Node("writer_probe", context=ctx)
        writer = Writer(node, queued=True, depth=100, write=write, pace=2e-4, burst=16, sleep=pauses.append)
        pub = writer.publisher(Int32, "paced", 10)
        pub.publish(b"0")
        assert entered.wait(5.0)
        for i in range(1, 50):
            pub.publish(str(i).encode())
        release.set()
        deadline = time.monotonic() + 5.0
        while len(written) < 50 and time.monotonic() < deadline:
            time.sleep(0.001)
        # a pause after each write that left more than 16 queued: 49 left after the first, then 48 .. 17
        assert written == [str(i).encode() for i in range(50)]
        assert pauses == [2e-4] * 33
        pauses.clear()
        for i in range(16):  # never more than `burst` queued: no pause
            pub.publish(str(i).encode())
        writer.close(5.0)
        assert len(written) == 66 and pauses == []
        node.destroy_node()


def test_a_write_that_raises_is_counted_and_the_next_ones_still_go_out() -> None:
    from rclpy.node import Node
    from std_msgs.msg import Int32

    from cdam_common.node import Writer

    written: list[bytes] = []

    def write(publisher: object, raw: bytes, message: object) -> str:
        if raw == b"bad":
            raise RuntimeError("no")
        written.append(raw)
        return ""

    with ros_session() as (ctx, _):
        node = Node("writer_probe", context=ctx)
        writer = Writer(node, queued=True, write=write)
        pub = writer.publisher(Int32, "raises", 10)
        for raw in (b"1", b"bad", b"2"):
            pub.publish(raw)
        writer.close(5.0)
        assert written == [b"1", b"2"] and writer.errors == 1
        node.destroy_node()
