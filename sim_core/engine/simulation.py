"""A simulation run: configuration, state, the complete log and the list of live changes.

This is the one object the CLI, the tuner, the sweeps and the server's sessions drive. It
advances only in whole control steps (the kernel's contract), takes changes between any
two steps without resetting the controller's internal state, and records each change with
the step it took effect at, so :func:`replay` repeats a live run exactly.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim_core.config.schema import ConfigError
from sim_core.config.values import REGISTRY, pack, resolve, to_json, validate
from sim_core.controllers import CONTROLLERS
from sim_core.engine import backends, pages
from sim_core.engine import layout as Lo
from sim_core.engine.kernel import run_steps
from sim_core.engine.snapshot import SimState, fits
from sim_core.model.plant import PlantParams, derive_plant, true_plant

STATUS_TEXT = {
    Lo.STATUS_NONFINITE: "the state became non-finite",
    Lo.STATUS_THETA1: "|theta1| exceeded sim.theta1_limit",
    Lo.STATUS_WHEEL: "|theta2_dot| exceeded sim.wheel_speed_limit",
}
REPLAY_VERSION = 1


class _KernelArray:
    """An attribute holding one of the kernel's arrays: replacing it renews
    :meth:`Simulation.kernel_arrays`."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, obj: Any, objtype: type | None = None) -> Any:
        return obj.__dict__[self.name]

    def __set__(self, obj: Any, value: np.ndarray) -> None:
        obj.__dict__[self.name] = value
        obj.__dict__["_kernel"] = None


@dataclass
class Event:
    """A change applied from control step ``step`` (time ``t`` = step dt, s)."""

    step: int
    t: float
    kind: str  # "set" or "push"
    changes: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"step": self.step, "t": self.t, "kind": self.kind, "changes": to_json(self.changes)}


class Simulation:
    """One run of the IWIP under one configuration.

    ``config`` are overrides on the registry's defaults (a preset's values, CLI ``--set``
    values...); ``preset`` and ``reading`` only name where they came from (a reading's
    overrides are already in ``config``). Keys marked not live (``sim.dt``, ``init.*``, ``sim.seed``, gains' initial
    values) take effect at the next :meth:`reset`.
    """

    _p = _KernelArray()  # the kernel's parameter vector (sim_core.config.values.pack)
    x = _KernelArray()  # plant state [theta1 (rad), theta1_dot (rad/s), theta2 (rad), theta2_dot (rad/s)]
    c = _KernelArray()  # controller state (its law's w, k1, integrals...)
    s = _KernelArray()  # sensor state (filters, held samples)
    rng = _KernelArray()  # the noise generator's state (uint64)
    _log = _KernelArray()  # the log buffer (rows x layout.COLUMNS)

    def __init__(
        self, config: Mapping[str, Any] | None = None, preset: str | None = None, reading: str | None = None
    ) -> None:
        self._kernel: tuple[np.ndarray, ...] | None = None
        self.k = 0  # the next control step (steps taken since the reset)
        self._base = 0  # step of the log buffer's first row (> 0 once a window dropped old rows)
        self.preset = preset
        self.reading = reading
        self.config: dict[str, Any] = resolve(config or {})
        self.pending: dict[str, Any] = {}
        self.max_rows: int | None = None  # cap on the log's allocated rows (see sim_core.engine.budget)
        self.window_rows: int | None = None  # rows kept in memory (None: every row since the reset)
        self.keep_from = 0  # with a window: rows of steps >= keep_from are never dropped (the owner has not saved them)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to t = 0 with the current configuration (pending changes applied).

        A push triggered by :meth:`push` is a one-off: its keys go back to what they were
        before it, so a reset does not repeat it (a push scheduled with :meth:`set` stays).
        """
        restore = getattr(self, "_before_push", {})
        cfg = resolve(self.config, restore, self.pending) if self.pending or restore else self.config
        self._p = pack(cfg)  # raises ConfigError (nothing changed) for an unsimulatable configuration
        self._dt = float(self._p[Lo.P_DT])
        self.config = cfg
        self.pending = {}
        self._before_push: dict[str, Any] = {}
        self.x = np.array([cfg["init.theta1"], cfg["init.theta1_dot"], cfg["init.theta2"], cfg["init.theta2_dot"]])
        self.c = CONTROLLERS[cfg["controller.name"]].initial_state(cfg).astype(np.float64)
        self.s = np.zeros(Lo.N_S)
        self.rng = np.array([cfg["sim.seed"]], dtype=np.uint64)
        self.k = 0
        self._base = 0
        self.keep_from = 0
        self._log = np.empty((1024, Lo.N_L))
        self.status = "ok"
        self.diverged_reason: str | None = None
        self.diverged_t: float | None = None
        self.events: list[Event] = []
        self.reset_config = dict(cfg)
        self._backend = backends.make(cfg, self._p)  # None: the kernel's own law (else sim_core/engine/backends.py)
        self._backend_name: str | None = None if self._backend is None else str(cfg["controller.backend"])

    @property
    def dt(self) -> float:
        """Control period, s."""
        return self._dt

    @property
    def t(self) -> float:
        """Simulation time of the next control step, s."""
        return self.k * self.dt

    @property
    def diverged(self) -> bool:
        """True once the run left sane bounds; :meth:`reset` recovers."""
        return self.status == "diverged"

    @property
    def log(self) -> np.ndarray:
        """The rows in memory (a view: rows x ``layout.COLUMNS``): every row since the last
        reset, or with :attr:`window_rows` set, those of steps :attr:`log_start`..k-1. A view
        stays valid while the run goes on: a row, once written, is never written again."""
        return self._log[: self.k - self._base]

    @property
    def log_start(self) -> int:
        """The step of :attr:`log`'s first row (0 unless a window dropped older rows)."""
        return self._base

    def log_rows(self, first_step: int, stop_step: int) -> np.ndarray:
        """A view of the rows of steps ``first_step..stop_step-1`` (within ``log_start..k``)."""
        if not self._base <= first_step <= stop_step <= self.k:
            raise ValueError(f"steps {first_step}..{stop_step} not within the log's {self._base}..{self.k}")
        return self._log[first_step - self._base : stop_step - self._base]

    @property
    def columns(self) -> tuple[str, ...]:
        """Names of the log's columns."""
        return Lo.COLUMNS

    @property
    def model(self) -> PlantParams:
        """The controller's model of the plant."""
        return derive_plant(self.config)

    @property
    def plant(self) -> PlantParams:
        """The simulated plant (model plus uncertainty)."""
        return true_plant(self.config)

    def state(self) -> dict[str, float]:
        """The plant state at the current time."""
        return {
            "t": self.t,
            "theta1": float(self.x[0]),
            "theta1_dot": float(self.x[1]),
            "theta2": float(self.x[2]),
            "theta2_dot": float(self.x[3]),
        }

    # ------------------------------------------------------------------ changes
    def set(self, changes: Mapping[str, Any], kind: str = "set") -> dict[str, Any]:
        """Validate and apply ``changes`` from the next control step on.

        All keys are validated before any is applied: on :class:`ConfigError` nothing
        changes. Returns the canonical values applied (non-live keys go to ``pending``).
        """
        clean: dict[str, Any] = {}
        for key, value in changes.items():
            clean[key] = validate(key, value)
        live = {k: v for k, v in clean.items() if REGISTRY[k].live}
        later = {k: v for k, v in clean.items() if not REGISTRY[k].live}
        candidate = resolve(self.config, live)
        p = pack(candidate)
        if later:  # what the next reset will run must be simulatable too
            pack(resolve(candidate, self.pending, later))
        asked = {self._backend_name, clean.get("controller.backend")}  # the backend in use, the next one
        for name in sorted(str(n) for n in asked - {None, backends.KERNEL}):
            backends.check({**candidate, "controller.backend": name})
        old_ctrl = self.config["controller.name"]
        old_config = self.config
        self.config = candidate
        self.pending.update(later)
        self._p = p
        self._dt = float(p[Lo.P_DT])
        if candidate["controller.name"] != old_ctrl:
            self.c = CONTROLLERS[candidate["controller.name"]].initial_state(candidate).astype(np.float64)
            if self._backend is not None:
                self._backend = backends.make({**candidate, "controller.backend": self._backend_name}, p)
        elif self._backend is not None:
            self._backend.load_params(p)
        for key in clean:
            if kind == "push":
                self._before_push.setdefault(key, old_config[key])
            else:
                self._before_push.pop(key, None)  # an explicit setting wins over the push
        self.events.append(Event(self.k, self.t, kind, clean))
        return clean

    def push(
        self, force: float | None = None, duration: float | None = None, height: float | None = None
    ) -> dict[str, Any]:
        """Trigger the punctual push now (at the next control step's time): peak ``force`` N,
        contact ``duration`` s, at ``height`` m above the pivot (None: as configured)."""
        changes: dict[str, Any] = {"push.t": self.t}
        if force is not None:
            changes["push.force"] = force
        if duration is not None:
            changes["push.duration"] = duration
        if height is not None:
            changes["push.height"] = height
        return self.set(changes, kind="push")

    def hold_push(self, force: float, height: float | None = None) -> dict[str, Any]:
        """Hold a horizontal ``force`` (N) at ``height`` (m above the pivot along the body) from
        the next control step until it is changed (0 releases it): the push by mouse. Recorded
        as a ``push`` event (a one-off: a reset releases it)."""
        changes: dict[str, Any] = {"perturb.force": force}
        if height is not None:
            changes["perturb.height"] = height
        return self.set(changes, kind="push")

    # ------------------------------------------------------------------ running
    def step(self, n: int = 1) -> np.ndarray:
        """Advance ``n`` control steps (fewer if the run diverges); return the new rows."""
        if n < 0:
            raise ValueError("n must be >= 0")
        if n == 0 or self.status == "diverged":
            return self._log[:0]
        a = self.reserve(n)
        runner = run_steps if self._backend is None else self._backend.run_steps
        done, status = runner(self._p, self.x, self.c, self.s, self.rng, a + self._base, n, self._log[a : a + n])
        return self.commit_steps(done, status)

    @property
    def compiled(self) -> bool:
        """True when the run steps with the compiled kernel (not a backend of ``sim_core/engine/backends.py``)."""
        return self._backend is None

    def use_backend(self, name: str, backend: backends.ControllerBackend) -> None:
        """Step from now on with ``backend`` (registered as ``name``) until the next reset, which
        builds the configured one again (e.g. a C module's float build in the loop)."""
        self._backend, self._backend_name = backend, name

    def kernel_arrays(self) -> tuple[np.ndarray, ...]:
        """The arrays :func:`~sim_core.engine.kernel.run_steps` updates, as it takes them: (p, x, c, s,
        rng, the log buffer), valid until one is replaced (a reset, a change of parameters or a
        grown log replaces one; rows shifted in place do not)."""
        kernel = self._kernel
        if kernel is None:
            kernel = self._kernel = (self._p, self.x, self.c, self.s, self.rng, self._log)
        return kernel

    @property
    def log_capacity(self) -> int:
        """Rows the log buffer holds from :attr:`log_start` before it must grow or shift."""
        return int(self._log.shape[0])

    def reserve(self, n: int) -> int:
        """Room in the log buffer for ``n`` more rows; returns the buffer row of step ``k``'s row."""
        need = self.k + n
        if need - self._base > self._log.shape[0]:
            self._make_room(need)
        return self.k - self._base

    def commit_steps(self, done: int, status: int) -> np.ndarray:
        """Account for ``done`` steps the kernel ran from step ``k`` into the rows :meth:`reserve`
        gave (``status``: the kernel's); returns their rows."""
        a = self.k - self._base
        self.k += done
        if status != Lo.STATUS_OK:
            self.status = "diverged"
            self.diverged_t = self.k * self.dt
            self.diverged_reason = f"diverged at t = {self.diverged_t:.4f} s: {STATUS_TEXT[status]}"
        return self._log[a : a + done]

    def _make_room(self, need: int) -> None:
        """Room up to step ``need``: the buffer grown (doubling; reserved at once at ``max_rows``
        when there is no window, or at the window's size plus half with one), or with a
        window, the rows before ``min(keep_from, need - window_rows)`` dropped. A new array
        whenever a view of the old one may be held (the rows a view shows never change); the
        rows shifted in place only when no view of the buffer exists."""
        base = self._base
        cap = self._log.shape[0]
        window = self.window_rows
        if window is not None:
            base = max(base, min(self.keep_from, self.k, need - window))
        want = need - base
        new_cap = max(want, 2 * cap) if want > cap else cap
        window_cap = None if window is None else window + max(window // 2, 1024)  # the window and half again
        if window_cap is not None and want <= window_cap:
            # straight to the window's size: np.empty only reserves it (the pages are touched as rows
            # arrive), so no doubling copies of a growing log stall the stepping thread
            new_cap = window_cap if want > cap else cap
        doubled = None
        if self.max_rows is not None and want <= self.max_rows:
            new_cap = min(new_cap, self.max_rows)  # growth stays within the owner's row budget
            if window is None and want > cap:
                # every row is kept, up to the owner's budget: reserved at once (the pages are
                # touched as rows arrive), so no doubling copy of a long log, hundreds of MB after
                # an hour at 1 kHz, stalls the stepping thread; doubling if it cannot be mapped
                doubled, new_cap = new_cap, self.max_rows
        held, shift = self.k - base, base - self._base
        self._kernel = None  # (the cached tuple of kernel_arrays refers to the buffer too)
        if new_cap == cap and shift > 0 and sys.getrefcount(self._log) <= 2:
            # nobody holds a view of the buffer (only this attribute and getrefcount's argument refer
            # to it): shift the rows down in place, in pieces that do not overlap, instead of paging
            # in a new buffer of the same size
            buf = self._log
            for a in range(0, held, shift):
                b = min(held, a + shift)
                buf[a:b] = buf[a + shift : b + shift]
        else:
            try:
                grown = pages.empty_log(new_cap, Lo.N_L)
            except (OSError, MemoryError):  # (the whole budget at once refused: grow as before)
                if doubled is None:
                    raise
                grown = pages.empty_log(doubled, Lo.N_L)
            grown[:held] = self._log[shift : shift + held]
            self._log = grown
        self._base = base

    def run(self, duration: float | None = None, events: Iterable[Event] = ()) -> None:
        """Run until ``duration`` (default ``sim.duration``), applying ``events`` at their steps."""
        if duration is None:
            duration = float(self.config["sim.duration"])
        n_total = round(duration / self.dt)
        queue = sorted(events, key=lambda e: e.step)
        for ev in queue:
            if ev.step > self.k:
                self.step(min(ev.step, n_total) - self.k)
            if self.diverged or ev.step > n_total:
                break
            self.set(ev.changes, kind=ev.kind)
        if not self.diverged and n_total > self.k:
            self.step(n_total - self.k)

    # ------------------------------------------------------------------ captured states
    def capture_state(self, extras: Mapping[str, np.ndarray] | None = None) -> SimState | None:
        """The run's full state now, between two steps (``sim_core/engine/snapshot.py``), with the
        owner's ``extras`` (copied); None when it cannot be captured: a diverged run, or a C
        backend (``controller.backend = c``: its controller state lives in the compiled module)."""
        if self._backend is not None or self.status != "ok":
            return None
        reset = self.reset_config
        changes = {k: v for k, v in self.config.items() if k not in reset or reset[k] != v}
        return SimState(
            self.k,
            len(self.events),
            to_json(changes),
            to_json(self.pending),
            to_json(self._before_push),
            self.x.copy(),
            self.c.copy(),
            self.s.copy(),
            self.rng.copy(),
            {name: np.array(vec, dtype=np.float64) for name, vec in (extras or {}).items()},
        )

    def load_state(self, state: SimState, events: Iterable[Event] = (), past: np.ndarray | None = None) -> None:
        """Continue from ``state``, captured from a run whose reset configuration is this one's
        (a fresh :class:`Simulation` of that run's replay document): its step, configuration,
        pending keys, push restore and arrays; ``events``: that run's events, of which the
        first ``state.events`` become this run's. The log starts at ``state.step``, or with
        ``past`` (that run's rows just before it, rows x ``layout.COLUMNS``, copied) before it.
        Raises :class:`ConfigError` (nothing changed) when the state does not fit."""
        held_rows = 0 if past is None else past.shape[0]
        if past is not None and (past.ndim != 2 or past.shape[1] != Lo.N_L or held_rows > state.step):
            raise ConfigError("state", f"{past.shape} rows before step {state.step}: not this run's log")
        held = list(events)[: state.events]
        if len(held) != state.events:
            raise ConfigError("state", f"it holds {state.events} events, the run has {len(held)}")
        if self._backend is not None:
            raise ConfigError("state", "a run on the C backend continues only by re-simulation")
        cfg = resolve(self.reset_config, state.changes)
        p = pack(cfg)
        pending = {k: validate(k, v) for k, v in state.pending.items()}
        before_push = {k: validate(k, v) for k, v in state.before_push.items()}
        n_c = CONTROLLERS[cfg["controller.name"]].initial_state(cfg).shape[0]
        sizes = {"x": (state.x, Lo.N_X), "c": (state.c, n_c), "s": (state.s, Lo.N_S), "rng": (state.rng, 1)}
        for name, (array, size) in sizes.items():
            if array.shape != (size,):
                raise ConfigError("state", f"its {name} holds {array.shape} values, this run {size}")
        self.config, self.pending, self._before_push = cfg, pending, before_push
        self._p = p
        self._dt = float(p[Lo.P_DT])
        self.x = np.array(state.x, dtype=np.float64)
        self.c = np.array(state.c, dtype=np.float64)
        self.s = np.array(state.s, dtype=np.float64)
        self.rng = np.array(state.rng, dtype=np.uint64)
        self.events = held
        log = np.empty((max(1024, 2 * held_rows), Lo.N_L))
        if past is not None:
            log[:held_rows] = past
        self._log = log
        self.k = state.step
        self._base = state.step - held_rows
        self.keep_from = self._base

    # ------------------------------------------------------------------ replay
    def replay_document(self) -> dict[str, Any]:
        """The configuration at the last reset plus every change since: repeats this run."""
        return {
            "version": REPLAY_VERSION,
            "preset": self.preset,
            "reading": self.reading,
            "config": to_json(self.reset_config),
            "events": [e.to_json() for e in self.events],
            "steps": self.k,
            "duration": self.t,
        }


def replay_events(doc: Mapping[str, Any]) -> list[Event]:
    """The ``set``/``push`` events of a replay document, validated (:class:`ConfigError` naming the event)."""
    raw_events = doc.get("events", [])
    if not isinstance(raw_events, list):
        raise ConfigError("events", "expected a list of events")
    events = []
    for i, e in enumerate(raw_events):
        try:
            ev = Event(int(e["step"]), float(e["t"]), str(e["kind"]), dict(e["changes"]))
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise ConfigError(f"events[{i}]", f"malformed event: {exc}") from None
        if ev.step < 0 or ev.kind not in ("set", "push"):
            raise ConfigError(
                f"events[{i}]", f"expected a step >= 0 and kind 'set' or 'push', got {ev.step}, {ev.kind!r}"
            )
        events.append(ev)
    return events


def replay(doc: Mapping[str, Any], window_rows: int | None = None) -> Simulation:
    """Re-run a :meth:`Simulation.replay_document` headless; the log matches the original.

    ``window_rows``: keep only about that many newest rows in memory (None: every row)."""
    sim = _start(doc)
    steps = replay_steps(doc)
    events = replay_events(doc)
    if window_rows is not None:
        sim.window_rows = window_rows
        sim.keep_from = steps  # nobody else needs the rows the window drops
    sim.run(duration=steps * sim.dt, events=events)
    return sim


def resume(
    doc: Mapping[str, Any], state: SimState, window_rows: int | None = None, past: np.ndarray | None = None
) -> Simulation:
    """:func:`replay` of ``doc`` from ``state`` (captured from that run) instead of from t = 0:
    the events after those it holds applied at their steps, up to the document's steps. The
    log starts at ``state.step`` (:attr:`Simulation.log_start`; the rows before are the run's),
    or with ``past``, the run's rows just before it (see :meth:`Simulation.load_state`).
    Raises :class:`ConfigError` when the state does not fit the document."""
    sim = _start(doc)
    steps = replay_steps(doc)
    events = replay_events(doc)
    if not fits(state, [e.step for e in events], steps):
        raise ConfigError("state", f"the state of step {state.step} does not fit this run's events and steps")
    sim.load_state(state, events, past)
    if window_rows is not None:
        sim.window_rows = window_rows
        sim.keep_from = steps  # nobody else needs the rows the window drops
    sim.run(duration=steps * sim.dt, events=events[state.events :])
    return sim


def _start(doc: Mapping[str, Any]) -> Simulation:
    """A fresh Simulation of a replay document's configuration, the document checked."""
    if not isinstance(doc, Mapping):
        raise ConfigError("replay", "expected a JSON object (the lab's configuration export)")
    if doc.get("version") != REPLAY_VERSION:
        raise ConfigError("version", f"unsupported replay version {doc.get('version')!r}")
    if not isinstance(doc.get("config"), dict):
        raise ConfigError("config", "missing or not an object")
    reading = doc.get("reading")
    return Simulation(doc["config"], preset=doc.get("preset"), reading=reading if isinstance(reading, str) else None)


def replay_steps(doc: Mapping[str, Any]) -> int:
    """The control steps a replay document asks for (a whole number >= 0); raises ConfigError."""
    steps = doc.get("steps", 0)
    if isinstance(steps, float) and steps.is_integer():  # JSON's 2565.0 is a whole number (as for int keys)
        steps = int(steps)
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        raise ConfigError("steps", f"expected a whole number of control steps >= 0, got {steps!r}")
    return steps
