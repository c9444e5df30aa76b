"""Optuna studies: their storage, seeds and first trials, and the workers that run them."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import socket
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import Any

from cdam_control.cli import UsageError
from cdam_control.config import ConfigError
from cdam_control.controllers import CONTROLLERS
from cdam_control.model import PlantParams, effective_inertia
from cdam_control.params import ControllerConfig, load_controller_config
from cdam_control.stability import violations
from cdam_control.tune.family import Family, Pair
from cdam_control.tune.objective import Objective, params_from_values, score, space, space_values, suggest

# --- studies ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Setup:
    """Everything a worker needs, picklable: the study is defined by `spec()`."""

    controllers: tuple[str, ...]
    trials: int
    repeats: int
    seed: int
    family: Family
    objective: Objective
    base_file: str
    storage_url: str
    study: str
    threads: int
    heartbeat: int = 10

    def spec(self, controller: str) -> dict[str, Any]:
        """What defines controller `controller`'s study: a changed one is a new study."""
        return {
            "controller": controller,
            "family": self.family.spec(),
            "objective": self.objective.spec(),
            "space": [asdict(d) for d in space(controller)],
            "seed": self.seed,
        }

    def study_name(self, controller: str, repeat: int) -> str:
        """The storage's name of one repeat's study."""
        return f"{self.study}.{controller}.{repeat}"


def spec_hash(spec: dict[str, Any]) -> str:
    """A short stable hash of a study's spec."""
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:16]


def make_storage(url: str, heartbeat: int = 10) -> Any:
    """The Optuna storage at `url` (an RDB URL, or `journal:PATH`), with heartbeats every
    `heartbeat` s."""
    import optuna

    if url.startswith("journal:"):
        from optuna.storages.journal import JournalFileBackend

        return optuna.storages.JournalStorage(JournalFileBackend(url[len("journal:") :]))
    from optuna.storages import RDBStorage, RetryHeartbeatStaleTrialCallback

    kwargs: dict[str, Any] = {"pool_pre_ping": True}
    if not url.startswith("sqlite"):
        kwargs.update(pool_size=2, max_overflow=2)
    from sqlalchemy.exc import IntegrityError, ProgrammingError

    for attempt in range(5):
        try:
            with warnings.catch_warnings():  # heartbeats are "experimental" in Optuna; we rely on them knowingly
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                return RDBStorage(
                    url,
                    engine_kwargs=kwargs,
                    heartbeat_interval=heartbeat,
                    grace_period=3 * heartbeat,
                    heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=3),
                )
        except (IntegrityError, ProgrammingError):  # another worker creating the schema at the same moment
            if attempt == 4:
                raise
            time.sleep(0.2 * (attempt + 1))
    raise AssertionError("unreachable")


def open_study(setup: Setup, storage: Any, controller: str, repeat: int, sampler_seed: int) -> Any:
    """Create or load one study; refuse one that was made for another controller or objective."""
    import optuna

    name = setup.study_name(controller, repeat)
    sampler = optuna.samplers.TPESampler(multivariate=True, seed=sampler_seed, constant_liar=True)
    study = optuna.create_study(
        study_name=name, storage=storage, direction="minimize", sampler=sampler, load_if_exists=True
    )
    spec = setup.spec(controller)
    held = study.user_attrs.get("spec_hash")
    if held is None:
        study.set_user_attr("spec_hash", spec_hash(spec))
        study.set_user_attr("controller", controller)
    elif held != spec_hash(spec):
        other = study.user_attrs.get("controller", "?")
        what = "another controller's study" if other != controller else "a study of another plant family or objective"
        raise UsageError(f"--study: '{name}' holds {what} (controller {other}); choose another --study name")
    return study


def enqueue_starts(study: Any, controller: str, setup: Setup) -> None:
    """Table 1 and the retuned set first (as close as the search space allows). For a plant other
    than the package's (a rig brought up with cdam-identify) also the shipped tuned set, as it is
    and with M̄ scaled by the plant's effective inertias over the package plant's: the tuned
    gains were found together with their M̄, so the ratio carries over, not the value. Also for the
    rig family, which is wider than the one the tuned set was found on. (Not for the package
    plant's own family: the study that produced the tuned set does not start from it.) Each
    start also as the controller's search space varies it (`Space.variants`: FNTSMC's with its
    boundary layer and conditional integrator on, where the start has the paper's sgn)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        package = PlantParams.from_yaml()
        files = ["controller.yaml", "controller_retuned.yaml"]
        other_plant = setup.family.plant != package
        if other_plant or setup.family.kind != "around":
            files.append("controller_tuned.yaml")
        variants = CONTROLLERS[controller].space.variants
        for f in files:
            p = load_controller_config(f).params_for(controller)
            study.enqueue_trial(space_values(controller, p), user_attrs={"start": f}, skip_if_exists=True)
            for what, kw in variants(p) if variants is not None else []:
                attrs = {"start": f"{f}, {what}"}
                study.enqueue_trial(space_values(controller, replace(p, **kw)), user_attrs=attrs, skip_if_exists=True)
        if not other_plant:
            return
        tuned = load_controller_config("controller_tuned.yaml").params_for(controller)
        ratio = [a / b for a, b in zip(effective_inertia(setup.family.plant), effective_inertia(package), strict=True)]
        scaled = replace(tuned, m_bar=tuple(m * r for m, r in zip(tuned.m_bar, ratio, strict=True)))
        attrs = {"start": f"controller_tuned.yaml, m_bar x ({ratio[0]:.3g}, {ratio[1]:.3g}) for this plant"}
        study.enqueue_trial(space_values(controller, scaled), user_attrs=attrs, skip_if_exists=True)


def make_objective(setup: Setup, controller: str, base: Any, torque_limit: Pair) -> Callable[[Any], float]:
    """The Optuna objective of `controller` on the family: a trial's set run on every variant,
    scored."""
    worker = f"{socket.gethostname()}:{os.getpid()}"

    def objective(trial: Any) -> float:
        IN_OBJECTIVE.set()
        try:
            return _objective(trial)
        finally:
            IN_OBJECTIVE.clear()

    def _objective(trial: Any) -> float:
        if getattr(trial.storage, "heartbeat_interval", None):
            # Optuna's heartbeat thread may write its first beat after this trial's first write; a
            # worker killed in between would leave a trial without a beat, which is never found
            # stale. One beat now, before anything else, closes that gap.
            trial.storage.record_heartbeat(trial._trial_id)
        trial.set_user_attr("worker", worker)
        values = suggest(trial, controller)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                params = params_from_values(controller, values, base)
            except ConfigError as exc:  # a point the dataclass refuses: scored, never raised
                trial.set_user_attr("reasons", [f"failed: {exc}"])
                return setup.objective.failed_rmse * 2
            res = setup.family.run(controller, params, torque_limit, setup.threads)
        value, details = score(res, setup.objective)
        for k, v in details.items():
            trial.set_user_attr(k, v)
        trial.set_user_attr("stability", violations(controller, params, 1e-3, torque_limit, setup.family.plant))
        return value

    return objective


def worker_seed(setup: Setup, controller: str, repeat: int, index: int) -> int:
    """Distinct per worker; reproducible for the default (embedded, one worker)."""
    salt = f"{setup.seed}/{controller}/{repeat}/{index}"
    if not setup.storage_url.startswith("journal:"):  # workers elsewhere: make it unique per process
        salt += f"/{socket.gethostname()}/{os.getpid()}"
    return int(hashlib.sha256(salt.encode()).hexdigest()[:8], 16)


# Ctrl-C: the first stops the study after the running trial; a second one interrupts the running
# trial's simulation (Optuna records it as failed). Never elsewhere: an interrupt inside Optuna's
# own bookkeeping can leave a journal lock behind, and one while it tells a trial's result ends in
# its UnboundLocalError traceback (seen with --workers 2).
STOP = threading.Event()
IN_OBJECTIVE = threading.Event()


def on_sigint(signum: int, frame: Any) -> None:
    """Ctrl-C: end after the running trial; a second one during a trial interrupts it."""
    if STOP.is_set() and IN_OBJECTIVE.is_set():
        raise KeyboardInterrupt
    STOP.set()


def _stop_if_asked(study: Any, trial: Any) -> None:
    if STOP.is_set():
        study.stop()


def run_worker(setup: Setup, index: int, on_trial: Callable[[str, int, Any], None] | None = None) -> None:
    """Optimise every (controller, repeat) study until its total budget is reached."""
    import optuna
    from optuna.study import MaxTrialsCallback
    from optuna.trial import TrialState

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = make_storage(setup.storage_url, setup.heartbeat)
    cfg = base_config(setup.base_file)
    for c in setup.controllers:
        for r in range(setup.repeats):
            if STOP.is_set():
                return
            study = open_study(setup, storage, c, r, worker_seed(setup, c, r, index))
            done = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
            if done >= setup.trials:
                continue
            callbacks: list[Any] = [MaxTrialsCallback(setup.trials, states=(TrialState.COMPLETE,)), _stop_if_asked]
            if on_trial is not None:
                callbacks.append(lambda s, t, c=c, r=r: on_trial(c, r, s))
            study.optimize(
                make_objective(setup, c, cfg.params_for(c), cfg.torque_limit),
                n_trials=setup.trials,
                callbacks=callbacks,
                gc_after_trial=False,
            )


def prepare_studies(setup: Setup) -> None:
    """Create (or check) every study and enqueue its starting trials, before any worker starts."""
    storage = make_storage(setup.storage_url, setup.heartbeat)
    for c in setup.controllers:
        for r in range(setup.repeats):
            enqueue_starts(open_study(setup, storage, c, r, 0), c, setup)


def _on_sigint_worker(signum: int, frame: Any) -> None:
    STOP.set()  # a worker finishes its trial: the terminal's second Ctrl-C reaches it too


def worker_process(setup: Setup, index: int) -> None:
    """A worker process: run the studies' trials until they are done or a stop is asked."""
    signal.signal(signal.SIGINT, _on_sigint_worker)
    try:
        run_worker(setup, index)
    except KeyboardInterrupt:
        pass


def base_config(path: str) -> ControllerConfig:
    """The params file the tuned sets start from (its rule-of-thumb warnings silenced)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_controller_config(path)


def recover_stale(setup: Setup) -> int:
    """Embedded storage only (one command owns it): a trial left RUNNING by an interrupted or
    killed run is failed and its point enqueued again, so nothing stays stuck."""
    import optuna
    from optuna.trial import TrialState

    storage = make_storage(setup.storage_url, setup.heartbeat)
    n = 0
    for s in optuna.get_all_study_summaries(storage, include_best_trial=False):
        study = optuna.load_study(study_name=s.study_name, storage=storage)
        for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
            if t.params:
                study.enqueue_trial(t.params, user_attrs={"retry_of": t.number})
            n += 1
    return n
