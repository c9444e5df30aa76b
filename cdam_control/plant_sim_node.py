"""`plant_sim_node`: plays the rig (cdam_control.model behind cdam_control.rig, the code
`cdam-sim` runs) in real time or in simulated time.

`engine: model` integrates model.py's equations with the parameters of `plant_file`;
`engine: mujoco` plays the MuJoCo rig of `model_file` (cdam_control.mujoco_plant: a geometry
.yaml or an MJCF .xml, the independent truth), with `base_acceleration`/`base_frequency`.

`scenario: sim1 | sim2 | experiment` takes that scenario's rig — payload, cable slack,
disturbances, encoder and current steps, transport delay — as the defaults of the parameters
below (a parameter given explicitly wins); with the same seed and the same torques in, topic
mode then gives the joint angles `cdam-sim` computes (test/test_rig.py).

`mode: can`: plays two C610 ESCs and M2006 P36 motors on a CAN bus instead of the topic: reads
command frames (0x200/0x1FF) for its `esc_ids`, applies the current through a first-order
current loop (`current_lag`), 1 mA steps and ±10 A, and each period sends feedback frames
(rotor angle before the 36:1 gearbox, rotor rpm, current) from the motor-side state of the
model. Like an ESC whose host went quiet, it keeps the last current: the driver must zero it.
The bus is the only transport delay here, and it is less than a period: a command the
controller answers within the period flows from the next period on, where the offline rig holds
it one period more (docs/simulation.md); `delay_samples` and `current_resolution` are for topic
mode.

`mode: topic`: subscribes `torque_command` (joint torque, matched by name), integrates the plant
with the torque held over each period, and publishes `joint_states` as the joint encoders would
(0.044° quantisation by default). The torque goes through the rig's actuation as in `cdam-sim`:
`delay_samples` periods late, in `current_resolution` steps, within ±10 A. A command older
than `command_timeout` counts as zero torque, as the driver would make it.

Each period (a loop thread with absolute deadlines; `loop: timer` uses an executor timer instead,
`loop: none` leaves it to the caller's `tick()`, as the tests do) it integrates one period and
publishes `joint_states` stamped with the node clock. With `publish_clock: true` the node is the
time source: each period advances simulated time by 1/rate_hz and publishes `/clock` first; the
other nodes run with `use_sim_time: true`.

Each second it reports its loop on `/diagnostics` ("plant_sim: loop"). In real time, a second in
which more than 1 % of its periods came late, or one came over 20 ms late, is WARN and logged
(every 10 s at most): the rig it plays then stops and jumps, and what runs against it is not what
would run on the rig (a computer that cannot give the loop its core; a MuJoCo rig's timestep
sets the loop's cost).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from cdam_common.node import (
    LOOP_KINDS,
    OK,
    SENSOR_QOS,
    WARN,
    Writer,
    check_overrides,
    dataclass_values,
    declare_dataclass,
    declare_realtime,
    declare_stats,
    diagnostic,
    finite,
    live_parameters,
    read_dataclass,
    run,
    set_stamp,
    stamp_ns,
    start_loop,
    write_stats,
)
from cdam_common.schema import check, live_names, param
from cdam_common.timing import MAX_CATCH_UP, LoopStats, behind_real_time
from cdam_common.wire import joint_state_template
from cdam_control.model import Plant, PlantParams
from cdam_control.mujoco_plant import MujocoPlant
from cdam_control.rig import (
    ENCODER_RESOLUTION,
    ENGINES,
    Esc,
    Rig,
    RigEffects,
    check_base_acceleration,
    rotor_counts,
    rotor_rpm,
)
from cdam_control.scenarios import POSE, SCENARIOS, Scenario
from cdam_driver.bus import INTERFACES, open_bus, to_frame, to_message
from cdam_driver.c610 import (
    COMMAND_IDS,
    COUNTS_PER_TURN,
    C610Error,
    Feedback,
    check_config,
    decode_command,
    encode_feedback,
    from_milliamps,
    to_milliamps,
    torque_of_current,
)

Pair = tuple[float, float]


@dataclass(frozen=True)
class RigSource:
    """What plant_sim_node plays (cdam_common.schema): declared first, since the payload's
    default follows from them."""

    scenario: str = param("", "the rig's defaults ('': the parameters alone)", choices=("", *SCENARIOS))
    mode: str = param("topic", "torque_command in, joint_states out | C610 frames", choices=("topic", "can"))
    engine: str = param("model", "model.py's equations (plant_file) | MuJoCo (model_file)", choices=ENGINES)
    plant_file: str = param("plant.yaml", "engine model: plant parameters (a bare name: config/)")
    model_file: str = param("rig_mujoco.yaml", "engine mujoco: rig geometry .yaml or MJCF .xml (a bare name: config/)")

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class PlantSimParameters:
    """How plant_sim_node plays it (cdam_common.schema); its rig effects are rig.RigEffects."""

    joints: tuple[str, str] = param(("joint1", "joint2"), "joint names")
    rate_hz: float = param(1000.0, "simulation and encoder rate [Hz]", lo=1.0, hi=1e4)
    initial_position: Pair = param(POSE, "link angles at start [rad]")
    payload: float = param(
        0.0,
        "end-effector payload [kg]; engine model: in all (default: the file's plus the scenario's); "
        "engine mujoco: added to the model file's payload body (default: the scenario's)",
        lo=0.0,
        hi=1.0,
    )
    base_acceleration: Pair = param(
        (0.0, 0.0), "engine mujoco: the base's sinusoidal acceleration, amplitude along x, y in the arm's plane [m/s^2]"
    )
    base_frequency: float = param(0.0, "engine mujoco: frequency of the base motion [Hz]", lo=0.0, hi=100.0)
    encoders: bool = param(True, "publish joint_states (false: a rig without joint encoders)")
    command_timeout: float = param(0.05, "older torque commands count as zero [s]", lo=1e-4, hi=10.0, live=True)
    publish_clock: bool = param(False, "be the time source: publish /clock in simulated time")
    loop: str = param(
        "thread", "thread (absolute deadlines) | timer (executor) | none (call tick())", choices=LOOP_KINDS
    )
    seed: int = param(0, "noise seed")
    interface: str = param("virtual", "can mode: the CAN bus", choices=INTERFACES)
    channel: str = param("cdam_sim", "can mode: CAN channel")
    esc_ids: tuple[int, ...] = param((1, 2), "can mode: C610 IDs played, one per joint", lo=1, hi=8, any_length=True)
    transmission_ratio: Pair = param((1.0, 1.0), "can mode: cable reduction per joint")
    direction: tuple[int, int] = param((1, 1), "can mode: +1 or -1 per joint", lo=-1, hi=1)
    current_lag: float = param(0.0005, "can mode: current-loop time constant [s]", lo=0.0, hi=0.1)

    def __post_init__(self) -> None:
        check(self)


class PlantSimNode(Node):
    """Plays the rig in real or simulated time: on topics, or as C610s and encoders behind a CAN
    bus (the module says which parameters choose what)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("plant_sim", **kwargs)
        declare_dataclass(self, "", RigSource())
        src = read_dataclass(self, "", RigSource)
        sc = SCENARIOS.get(src.scenario)
        fx = sc.effects if sc is not None else RigEffects(encoder_resolution=ENCODER_RESOLUTION)
        file_plant = PlantParams.from_yaml(src.plant_file) if src.engine == "model" else None
        carried = (file_plant.payload if file_plant else 0.0) + (sc.payload if sc else 0.0)
        declare_dataclass(self, "", replace(PlantSimParameters(), payload=carried))
        declare_dataclass(self, "", fx)  # the rig effects, as rig.RigEffects describes them
        declare_stats(self)
        self.realtime = declare_realtime(self)
        check_overrides(self)
        cfg = self.cfg = read_dataclass(self, "", PlantSimParameters)
        check_base_acceleration(cfg.base_acceleration, src.engine)
        self.joints = list(cfg.joints)
        self.h = 1.0 / cfg.rate_hz
        self.plant: Plant | MujocoPlant
        if file_plant is not None:
            params = sc.plant(file_plant) if sc is not None else file_plant
            self.plant = Plant(params.with_(payload=cfg.payload))  # compiled, without the GIL
        else:
            self.plant = self._mujoco(sc, src.model_file)
        self.plant.reset(list(cfg.initial_position))
        self.rig = Rig(self.plant, self._effects(), self.h, cfg.seed)
        self.add_post_set_parameters_callback(lambda _: self.rig.set_effects(self._effects()))
        self._u = [0.0, 0.0]
        self._u_stamp: int | None = None
        self.rejected = 0
        self.steps = 0
        self._clock_master = cfg.publish_clock
        self._sim_ns = 0
        self._sample_ns: int | None = None  # the encoders' last stamp in real time
        self.live = live_parameters(self, live_names(PlantSimParameters))
        self._js = joint_state_template(self.joints, len(self.joints), 0, 0)  # filled in place each period
        # Off the loop's thread, as the driver's (sim_rig runs the driver's cycle on this thread),
        # unless this node is the clock: then nothing keeps wall time, and each period's /clock and
        # joint states must be out, in that order, before the next period starts.
        self.writer = Writer(self, queued=not self._clock_master)
        self.pub_js = self.writer.publisher(JointState, "joint_states", SENSOR_QOS) if cfg.encoders else None
        self.pub_clock = self.writer.publisher(Clock, "/clock", 10) if self._clock_master else None
        self.bus: Any = None
        if src.mode == "can":
            self._setup_can()
        else:
            self.create_subscription(JointState, "torque_command", self._on_torque, SENSOR_QOS)
        self.stats = LoopStats(self.h)
        self.pub_diag = self.writer.publisher(DiagnosticArray, "/diagnostics", 10)
        self.behind = ""  # why the last second did not keep real time, or ''
        self.create_timer(1.0, self._on_diagnostics)
        # Called at the end of every period, on the loop's thread, with the stamp of its encoder
        # reading (sim_rig: the driver's cycle, whose feedback was sent at that same instant).
        self.after_period: Callable[[int], None] | None = None
        self.sampled_ns = 0  # the stamp of the last period's encoder reading and feedback
        loop = cfg.loop
        self.ticks_on_executor = loop == "timer"  # cdam_common.node.run sets that thread up
        self._loop = start_loop(self, loop, self.h, self._on_period, "plant-loop", self.realtime)
        rig = src.plant_file if src.engine == "model" else f"MuJoCo {src.model_file}"
        self.get_logger().info(f"{src.mode} mode, plant {rig}, {1 / self.h:g} Hz")

    def _mujoco(self, sc: Scenario | None, model_file: str) -> MujocoPlant:
        cfg = self.cfg
        plant = MujocoPlant(model_file, (self.joints[0], self.joints[1]), cfg.base_acceleration, cfg.base_frequency)
        plant.add(cfg.payload, sc.slack if sc is not None and sc.slack else (0.0, 0.0))
        return plant

    def _on_torque(self, msg: JointState) -> None:
        names = list(msg.name)
        if len(msg.effort) != len(names) or any(j not in names for j in self.joints):
            self.rejected += 1
            return
        u = [float(msg.effort[names.index(j)]) for j in self.joints]
        if not finite(u):
            self.rejected += 1
            return
        self._u = u
        self._u_stamp = stamp_ns(msg.header.stamp)

    def _setup_can(self) -> None:
        cfg = self.cfg
        self.esc_ids = list(cfg.esc_ids)
        check_config(self.esc_ids)
        self.kt = float(self.get_parameter("torque_constant").value)  # a rig effect (live)
        self.ratio = list(cfg.transmission_ratio)
        self.direction = list(cfg.direction)
        lag = cfg.current_lag
        self.escs = [Esc(self.h, lag, self.rig.effects.current_limit) for _ in self.esc_ids]
        self.frames_refused = 0
        self.bus = open_bus(cfg.interface, cfg.channel)

    def _read_commands(self) -> None:
        while True:
            msg = self.bus.recv(0.0)
            if msg is None:
                return
            frame = to_frame(msg)
            if frame.arbitration_id not in COMMAND_IDS:
                continue  # feedback of other ESCs
            try:
                ma = decode_command(frame)
            except C610Error:
                self.frames_refused += 1
                continue
            for i, esc in enumerate(self.esc_ids):
                if esc in ma:
                    self.escs[i].target = from_milliamps(ma[esc])

    def _can_torque(self) -> list[float]:
        self._read_commands()
        return [torque_of_current(self.escs[i].step(), self.kt, self.ratio[i], self.direction[i]) for i in range(2)]

    @property
    def current(self) -> list[float]:
        """The currents the simulated ESCs deliver [A] (CAN mode)."""
        return [e.current for e in self.escs]

    def _send_feedback(self) -> None:
        x = self.plant.x
        for i, esc in enumerate(self.esc_ids):
            angle = int(rotor_counts(x[4 + i], self.ratio[i], self.direction[i])) % COUNTS_PER_TURN
            rpm = int(rotor_rpm(x[6 + i], self.ratio[i], self.direction[i]))
            frame = encode_feedback(Feedback(esc, angle, rpm, to_milliamps(self.escs[i].current)))
            self.bus.send(to_message(frame))

    def on_shutdown(self) -> None:
        """Stop the loop thread and release the bus."""
        if self._loop is not None:
            self._loop.stop()
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None
        write_stats(self, self.stats, {"steps": float(self.steps)})

    def destroy_node(self) -> None:
        """Stop the loop thread, release the bus, then destroy the node."""
        self.on_shutdown()  # the loop thread stops with its node; the bus is released
        self.writer.close()
        super().destroy_node()

    def now_ns(self) -> int:
        """The plant's time [ns]: its own simulated clock when it is the clock master, the node's
        clock otherwise."""
        return self._sim_ns if self._clock_master else self.get_clock().now().nanoseconds

    def _torque(self, now: int) -> list[float]:
        if self._u_stamp is None or (now - self._u_stamp) * 1e-9 > self.live["command_timeout"]:
            return [0.0, 0.0]
        return self._u

    def _effects(self) -> RigEffects:
        return RigEffects(**dataclass_values(self, "", RigEffects, {}))

    def _advance(self, now: int) -> None:
        if self.bus is not None:
            self.rig.advance(self._can_torque())
        else:
            self.rig.step(self._torque(now))
        self.steps += 1
        if self.bus is not None:
            self._send_feedback()

    def measured(self) -> list[float]:
        """The link angles as the encoders read them now [rad]."""
        return self.rig.measured()

    def tick(self) -> None:
        """One period: integrate with the held torque, then publish the encoders."""
        if self._clock_master:
            self._advance(self._sim_ns)
            self._sim_ns += round(self.h * 1e9)
            clk = Clock()
            set_stamp(clk.clock, self._sim_ns)
            assert self.pub_clock is not None
            self.pub_clock.publish(clk)
            self.sampled_ns = self._sim_ns
        else:
            self._advance(self.now_ns())
            self.sampled_ns = self.sample_ns()  # the encoders are read after the period
        self.publish_state(self.sampled_ns)

    def sample_ns(self) -> int:
        """The stamp of this period's encoder reading in real time [ns]: one period after the
        last one's, as the plant stepped one, while that lies within MAX_CATCH_UP periods before
        now; else now (the first, a loop that restarted its schedule, or a period run early).
        Periods the loop makes up back to back so keep their spacing: stamped as they ran, a
        link that moved 1 ms in each would read as moving ten times as fast (its guard trips)."""
        now = self.now_ns()
        step = round(self.h * 1e9)
        s = None if self._sample_ns is None else self._sample_ns + step
        if s is None or s > now or now - s > MAX_CATCH_UP * step:
            s = now
        self._sample_ns = s
        return s

    def publish_state(self, stamp: int) -> None:
        """Publish the measured joint state stamped `stamp` [ns], where the node publishes joint
        states (topic mode)."""
        if self.pub_js is None:
            return
        self.pub_js.publish(self._js.fill(stamp, self.measured()))

    def _on_diagnostics(self) -> None:
        values = self.stats.window()
        ticks = self.stats.window_ticks
        first = ticks == self.stats.ticks  # no window before this one had a tick
        v = dict(values)
        # In simulated time nothing waits on the plant's wall clock; in real time a plant that
        # falls behind plays a rig that stops and jumps, and what runs against it says so. (Not
        # in the first window: the loop starts while its process still builds the other nodes.)
        self.behind = (
            ""
            if self._clock_master or first
            else behind_real_time(ticks, int(v["deadline_misses"]), float(v.get("period_max_ms", 0.0)), self.h)
        )
        if self.behind:
            self.get_logger().warning(
                f"not keeping real time: {self.behind}. The rig it plays stops and jumps, so what runs "
                "against it now is not what would run on the rig; give its loop a core (top -H shows "
                "plant-loop's share; a MuJoCo rig's timestep sets its cost)",
                throttle_duration_sec=10.0,
            )
        text = f"behind real time: {self.behind}" if self.behind else "running"
        self.pub_diag.publish(
            diagnostic(
                self,
                "plant_sim: loop",
                WARN if self.behind else OK,
                text,
                [*values, ("steps", str(self.steps)), *self.writer.values()],
            )
        )

    def _on_period(self) -> None:
        self.stats.tick(time.monotonic())
        self.tick()
        if self.after_period is not None:
            self.after_period(self.sampled_ns)


def main(args: list[str] | None = None) -> int:
    """The `plant_sim_node` entry point."""
    return run(lambda: PlantSimNode(), args)


if __name__ == "__main__":
    sys.exit(main())
