"""In-process ROS 2 test harness: a private Context per test on its own domain, one executor,
bounded spin loops, simulated time driven by the test."""

from __future__ import annotations

import contextlib
import fcntl
import itertools
import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from cdam_common.node import SENSOR_QOS, set_stamp, stamp_ns
from cdam_control.control_manager import connect
from cdam_control.controller_node import ControllerNode
from cdam_control.plant_sim_node import PlantSimNode
from cdam_control.reference_node import ReferenceNode
from cdam_driver.driver_node import DriverNode

_DOMAINS = itertools.count()
# One lock file per domain, machine-wide: two test runs at once (two clones, CI beside a shell)
# walk the same sequences of domains, and a session on a domain another run is using reads that
# run's messages (a motor_states stamped on another clock, a second publisher).
_CLAIMS = Path(tempfile.gettempdir()) / "cdam_test_domains"


def claims_dir() -> Path:
    """The directory of the domain claims, made on first use for every user of the machine."""
    if not _CLAIMS.is_dir():
        _CLAIMS.mkdir(exist_ok=True)
        with contextlib.suppress(OSError):  # every user's runs claim here (as in /tmp itself)
            _CLAIMS.chmod(0o1777)
    return _CLAIMS


def _claim(domain: int) -> int | None:
    """An exclusive lock on `domain` for this process (its file descriptor; closing it releases
    the lock), or None where another process holds it."""
    try:  # (read-only: a lock file another user made is still ours to lock)
        fd = os.open(claims_dir() / f"{domain}.lock", os.O_CREAT | os.O_RDONLY, 0o666)
    except OSError:  # (a directory this user cannot write): counted as held
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def _claim_first(domains: Iterator[int], what: str) -> tuple[int, int]:
    """The first of `domains` that no other process holds, and its claim's descriptor."""
    for domain in domains:
        fd = _claim(domain)
        if fd is not None:
            return domain, fd
    raise RuntimeError(f"every {what} is held by another process ({_CLAIMS})")


def next_domain() -> int:
    """A domain for an in-process session: 100-199."""
    base = int(os.environ.get("ROS_DOMAIN_ID", "100"))
    return 100 + (base + next(_DOMAINS) * 7) % 100


@contextmanager
def claimed_domain() -> Iterator[int]:
    """The next session domain (`next_domain`) that no other process on this machine is using,
    held for the block."""
    domain, fd = _claim_first((next_domain() for _ in range(100)), "test domain 100-199")
    try:
        yield domain
    finally:
        os.close(fd)


_PROCESS_DOMAINS = itertools.count()
_process_claim: list[int] = []  # the fd of the last child's domain, held until the next


def process_domain() -> int:
    """A domain for a child process: 200-231, apart from the sessions' 100-199, and one no other
    process on this machine holds (held until the next call). A child killed or ended mid-start
    may leave its participant behind until its lease ends (a publisher that discovery names
    _NODE_NAME_UNKNOWN_); on a domain shared with a later in-process test that ghost is a second
    torque_command publisher, and the driver rightly refuses every command."""
    base = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    while _process_claim:
        os.close(_process_claim.pop())
    candidates = (200 + (base + next(_PROCESS_DOMAINS) * 5) % 32 for _ in range(32))
    domain, fd = _claim_first(candidates, "child-process test domain 200-231")
    _process_claim.append(fd)
    return domain


@contextmanager
def ros_session() -> Iterator[tuple[Context, SingleThreadedExecutor]]:
    assert os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST"
    with claimed_domain() as domain:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain)
        executor = SingleThreadedExecutor(context=ctx)
        try:
            yield ctx, executor
        finally:
            for node in list(executor.get_nodes()):
                executor.remove_node(node)
                node.destroy_node()
            executor.shutdown()
            rclpy.try_shutdown(context=ctx)


def spin_until(executor: SingleThreadedExecutor, done: Callable[[], bool], max_spins: int = 200) -> bool:
    """spin_once until `done()` or `max_spins`; True if done."""
    for _ in range(max_spins):
        if done():
            return True
        executor.spin_once(timeout_sec=0.01)
    return done()


def sim_time() -> list[Parameter]:
    return [Parameter("use_sim_time", value=True)]


class Probe:
    """A test node: records messages of given topics, publishes what the test asks."""

    def __init__(self, ctx: Context, executor: SingleThreadedExecutor, name: str = "probe") -> None:
        self.node = Node(name, context=ctx)
        executor.add_node(self.node)
        self.received: dict[str, list[Any]] = {}
        self._pubs: dict[str, Any] = {}
        self._clock = self.node.create_publisher(Clock, "/clock", 10)

    def record(self, msg_type: type, topic: str, qos: Any = SENSOR_QOS) -> list[Any]:
        box: list[Any] = []
        self.received[topic] = box
        self.node.create_subscription(msg_type, topic, box.append, qos)
        return box

    def publish(self, msg_type: type, topic: str, msg: Any, qos: Any = SENSOR_QOS) -> None:
        if topic not in self._pubs:
            self._pubs[topic] = self.node.create_publisher(msg_type, topic, qos)
        self._pubs[topic].publish(msg)

    def clock(self, ns: int) -> None:
        c = Clock()
        set_stamp(c.clock, ns)
        self._clock.publish(c)


def wait_for_subscribers(executor: SingleThreadedExecutor, node: Node, topic: str, n: int = 1) -> bool:
    return spin_until(executor, lambda: node.count_subscribers(topic) >= n, 500)


CONFIG = Path(__file__).resolve().parents[1] / "config"
RETUNED = ["--ros-args", "--params-file", str(CONFIG / "controller_retuned.yaml")]


class Loop:
    """plant_sim (time source, ticked by the test) + controller + reference in one executor."""

    def __init__(self, ctx, executor, controller: str, lead: float = 0.0, **plant: object) -> None:
        overrides = [Parameter("loop", value="none"), Parameter("publish_clock", value=True)]
        overrides += [Parameter(k, value=v) for k, v in plant.items()]
        self.plant = PlantSimNode(context=ctx, parameter_overrides=overrides)
        self.ctrl = ControllerNode(
            context=ctx, cli_args=RETUNED, parameter_overrides=[*sim_time(), Parameter("controller", value=controller)]
        )
        self.ref = ReferenceNode(
            context=ctx,
            parameter_overrides=[
                *sim_time(),
                Parameter("lead_time", value=lead),
                Parameter("republish_period", value=0.0),
            ],
        )
        self.executor = executor
        for n in (self.plant, self.ctrl, self.ref):
            executor.add_node(n)
        self.probe = Probe(ctx, executor)
        self.torque = self.probe.record(JointState, "torque_command")
        self.refs = self.probe.record(JointTrajectory, "reference_sample")
        self.states = self.probe.record(JointState, "joint_states")
        assert wait_for_subscribers(executor, self.plant, "joint_states", 2)
        assert wait_for_subscribers(executor, self.ctrl, "torque_command", 2)

    def run(self, seconds: float, on_tick=None) -> None:
        for k in range(round(seconds * 1000)):
            self.plant.tick()
            stamp = self.plant.now_ns()

            def answered(stamp: int = stamp, k: int = k) -> bool:
                return self.plant._u_stamp == stamp or (self.ctrl.counts["ticks"] == 0 and k < 5)

            spin_until(self.executor, answered, 50)
            # The controller prepares a trajectory on its own thread, in wall time: simulated time
            # waits for it (real time hardly notices it).
            if self.ctrl.trajectory_busy():
                spin_until(self.executor, lambda: not self.ctrl.trajectory_busy(), 1000)
            if on_tick is not None:
                on_tick(k)

    def errors_deg(self, after_s: float) -> np.ndarray:
        """e = q_r − q per tick, from reference_sample and joint_states with equal stamps."""
        q = {stamp_ns(m.header.stamp): list(m.position) for m in self.states}
        rows = [
            np.array(m.points[0].positions) - np.array(q[stamp_ns(m.header.stamp)])
            for m in self.refs
            if stamp_ns(m.header.stamp) in q and stamp_ns(m.header.stamp) >= after_s * 1e9
        ]
        return np.degrees(np.array(rows))


class CanLoop:
    """The rig over the virtual CAN bus in simulated time: plant_sim (CAN mode, time source,
    ticked by the test) + driver_node + controller_node + reference_node (+ whatever else the
    test adds to the executor). `plant` and `driver` are extra parameters of those nodes;
    `manager`: the driver and the controller wired in-process as control_manager wires them."""

    def __init__(
        self,
        ctx,
        executor,
        params_file: Path,
        controller: str,
        reference: dict[str, object] | None = None,
        plant: dict[str, object] | None = None,
        driver: dict[str, object] | None = None,
        manager: bool = False,
    ) -> None:
        ch = f"canloop_{os.getpid()}_{next(_DOMAINS)}"
        self.channel = ch  # the virtual CAN bus: a test may listen on it
        bus = [Parameter("interface", value="virtual"), Parameter("channel", value=ch)]
        over = [Parameter("mode", value="can"), *bus, Parameter("loop", value="none")]
        over += [Parameter("publish_clock", value=True)]
        self.plant = PlantSimNode(context=ctx, parameter_overrides=over + _params(plant))
        self.driver = DriverNode(
            context=ctx,
            parameter_overrides=[*bus, Parameter("loop", value="none"), *_params(driver)],
            in_process=manager,
        )
        self.driver.now_ns = self.plant.now_ns
        self.ctrl = ControllerNode(
            context=ctx,
            cli_args=["--ros-args", "--params-file", str(params_file)],
            parameter_overrides=[*sim_time(), Parameter("controller", value=controller)],
            sink=self.driver.take_torque if manager else None,
            in_process_motor_states=manager,
        )
        if manager:
            connect(self.driver, self.ctrl)
        # Republished: a trajectory sent as the subscriber matches can be lost (DDS discovery);
        # the controller takes the first copy that arrives and ignores the repeats.
        ref = {"lead_time": 0.5, "republish_period": 0.2, **(reference or {})}
        self.ref = ReferenceNode(context=ctx, parameter_overrides=[*sim_time(), *_params(ref)])
        self.executor = executor
        for n in (self.plant, self.driver, self.ctrl, self.ref):
            executor.add_node(n)
        self.probe = Probe(ctx, executor)
        self.refs = self.probe.record(JointTrajectory, "reference_sample")
        if not manager:  # (control_manager: the torque goes to the driver in-process)
            assert wait_for_subscribers(executor, self.ctrl, "torque_command", 1)
        assert wait_for_subscribers(executor, self.ctrl, "reference_sample", 1)
        assert wait_for_subscribers(executor, self.ref, "reference_trajectory", 1)
        # and the reader side: a trajectory sent before the subscriber has matched is lost
        assert spin_until(executor, lambda: self.ctrl.count_publishers("reference_trajectory") >= 1, 500)
        assert spin_until(executor, lambda: self.ctrl.count_subscribers("joint_states") >= 1, 500)
        for _ in range(20):  # the matches settle on both sides (a publisher sees a subscriber first)
            executor.spin_once(timeout_sec=0.005)
        self.measured: dict[int, list[float]] = {}  # stamp → the joint encoders' reading (true link angle)
        self.trajectory_handed_over = False

    def run(self, seconds: float, settle: Callable[[], bool] | None = None) -> None:
        """Tick the rig; `settle`: spin each period until it holds (other subscribers caught up)."""
        for _ in range(round(seconds * 1000)):
            self.plant.tick()
            self.measured[self.plant.now_ns()] = self.plant.measured()
            self.driver.cycle()
            now = self.plant.now_ns()
            # the controller has ticked on this period's joint state (its reference_sample, stamped
            # with it, is in) and its command has reached the driver: a step that ends earlier
            # leaves the controller one sample behind for good
            spin_until(
                self.executor,
                lambda now=now: (
                    ((bool(self.refs) and stamp_ns(self.refs[-1].header.stamp) >= now) or bool(self.ctrl.sup.tripped))
                    and (self.driver.core.command_received or 0) >= now
                ),
                200,
            )
            if (
                self.plant.now_ns() == 400_000_000
                and self.ctrl.sup.traj is None
                and self.ctrl.sup.traj_ready is None
                and self.ref._stamp is not None
            ):
                # Here, now and then, a fresh participant's reliable reader gets none of the
                # trajectory's copies although both ends report the match; hand the same bytes
                # to the controller's callback so that the rest of the test runs (and say so).
                self.trajectory_handed_over = True
                print("CanLoop: reference_trajectory not delivered by 0.4 s; handed to the controller directly")
                self.ctrl._on_trajectory(bytes(self.ref._raw))
            if self.ctrl.trajectory_busy():
                spin_until(self.executor, lambda: not self.ctrl.trajectory_busy(), 1000)

            # every node's clock is at the plant's time, every tick's reference_sample has reached
            # the probe, and whatever `settle` waits for holds
            def settled(now: int = now) -> bool:
                clocks = self.ref.get_clock().now().nanoseconds >= now <= self.ctrl.get_clock().now().nanoseconds
                c = self.ctrl.counts  # a tick zeroed for want of motor_states publishes no reference_sample
                # nor does a tick the guard zeroed
                refs = len(self.refs) >= c["ticks"] - c["stale_motor_states"] or bool(self.ctrl.sup.tripped)
                return clocks and refs and (settle is None or settle())

            spin_until(self.executor, settled, 100)

    def rmse_deg(self, after_s: float) -> np.ndarray:
        """RMSE of q_r − q (the link's encoders) per joint over the ticks after `after_s`."""
        rows = []
        for m in self.refs:
            st = stamp_ns(m.header.stamp)
            # the controller's reference at stamp k is tracked by the link angle it measured then
            if st >= after_s * 1e9 and st in self.measured:
                rows.append(np.array(m.points[0].positions) - np.array(self.measured[st]))
        e = np.degrees(np.array(rows))
        return np.sqrt(np.mean(e**2, axis=0))


def _params(values: dict[str, object] | None) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in (values or {}).items()]


def start_until_running(cmd: list[str], env: dict[str, str], timeout: float = 60.0) -> tuple[Any, str]:
    """Start an executable and read its output until it logs "running" (or ends): the process,
    and what it printed so far."""
    import subprocess
    import time

    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    lines = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        lines.append(line)
        if "running" in line or not line:
            break
    return proc, "".join(lines)


class Lifecycle:
    """A managed node's lifecycle services, called as `ros2 lifecycle set` would."""

    def __init__(self, probe: Probe, executor: SingleThreadedExecutor, node: str) -> None:
        from lifecycle_msgs.srv import ChangeState, GetState

        self.executor = executor
        self._change = probe.node.create_client(ChangeState, f"/{node}/change_state")
        self._get = probe.node.create_client(GetState, f"/{node}/get_state")
        assert spin_until(executor, lambda: self._change.service_is_ready() and self._get.service_is_ready(), 500)

    def _call(self, client: Any, request: Any) -> Any:
        fut = client.call_async(request)
        assert spin_until(self.executor, fut.done, 500)
        return fut.result()

    def change(self, transition: int) -> bool:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        return bool(self._call(self._change, ChangeState.Request(transition=Transition(id=transition))).success)

    def state(self) -> str:
        from lifecycle_msgs.srv import GetState

        return str(self._call(self._get, GetState.Request()).current_state.label)
