"""A run's full state at one control step, as bytes: what a :class:`Simulation` needs to continue exactly.

:meth:`Simulation.capture_state` takes a :class:`SimState` between two steps: the step counter,
how many of the run's ``set``/``push`` events it already holds, the configuration in force
(as its changes since the last reset), the pending non-live keys, the values a one-off push
will give back, and the arrays the kernel updates (plant state ``x``, controller state ``c``,
sensor state ``s``, the noise generator's ``rng``). The parameter vector is not stored: it is
``pack(config)``, recomputed on load. ``extras`` are named float vectors an owner keeps in
step with the run (the server's running metrics). :func:`sim_core.engine.simulation.resume`
continues the run from one, bit for bit as if it had never stopped (tested).

:meth:`SimState.encode` gives a small binary record (about 600 B): a magic, a format number,
a JSON header and the arrays' raw little-endian bytes; :meth:`SimState.decode` reads it back
and raises :class:`StateFormatError` on anything else.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

MAGIC = b"IWST"
FORMAT = 1  # the record's layout; a reader refuses other numbers
_HEAD = struct.Struct("<4sHI")  # magic, format, header bytes
_ARRAYS = ("x", "c", "s", "rng")


class StateFormatError(ValueError):
    """Bytes that are not a state record this lab reads."""


@dataclass(frozen=True)
class SimState:
    """A run's state between control steps ``step - 1`` and ``step`` (see the module docstring).

    ``events``: how many of the run's ``set``/``push`` events (``Simulation.events``) it holds;
    ``changes``: the configuration in force as JSON values that differ from the last reset's;
    ``pending`` and ``before_push``: JSON values (``sim_core.config.values.to_json``).
    """

    step: int
    events: int
    changes: dict[str, Any]
    pending: dict[str, Any]
    before_push: dict[str, Any]
    x: np.ndarray  # plant state: theta1 (rad), theta1_dot (rad/s), theta2 (rad), theta2_dot (rad/s)
    c: np.ndarray  # controller state (its law's w, k1, integrals...)
    s: np.ndarray  # sensor state (held samples, filtered rates)
    rng: np.ndarray  # the noise generator's state (uint64)
    extras: dict[str, np.ndarray] = field(default_factory=dict)  # owner's float64 vectors at the same step

    def encode(self) -> bytes:
        """The binary record (module docstring)."""
        arrays = [("x", self.x, "<f8"), ("c", self.c, "<f8"), ("s", self.s, "<f8"), ("rng", self.rng, "<u8")]
        arrays += [(f"extra:{name}", vec, "<f8") for name, vec in sorted(self.extras.items())]
        payload = [np.ascontiguousarray(a, dtype=kind).tobytes() for _name, a, kind in arrays]
        header = {
            "step": int(self.step),
            "events": int(self.events),
            "changes": self.changes,
            "pending": self.pending,
            "before_push": self.before_push,
            "arrays": [[name, kind, len(blob) // 8] for (name, _a, kind), blob in zip(arrays, payload, strict=True)],
        }
        text = json.dumps(header, separators=(",", ":")).encode()
        return _HEAD.pack(MAGIC, FORMAT, len(text)) + text + b"".join(payload)

    @classmethod
    def decode(cls, blob: bytes) -> SimState:
        """The state of a record :meth:`encode` made; raises :class:`StateFormatError`."""
        try:
            magic, version, n = _HEAD.unpack_from(blob)
            if magic != MAGIC or version != FORMAT:
                raise StateFormatError(f"not a state record of format {FORMAT} (magic {magic!r}, format {version})")
            header = json.loads(bytes(blob[_HEAD.size : _HEAD.size + n]))
            at = _HEAD.size + n
            arrays: dict[str, np.ndarray] = {}
            for name, kind, count in header["arrays"]:
                if kind not in ("<f8", "<u8") or not isinstance(count, int) or count < 0:
                    raise StateFormatError(f"array {name!r}: {kind!r} x {count!r}")
                arrays[str(name)] = np.frombuffer(blob, dtype=kind, count=count, offset=at).astype(kind[1:])
                at += 8 * count
            if at != len(blob):
                raise StateFormatError(f"{len(blob) - at} bytes after the last array")
            step, events = header["step"], header["events"]
            if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in (step, events)):
                raise StateFormatError(f"step {step!r}, events {events!r}: expected whole numbers >= 0")
            changes, pending, before_push = (header[k] for k in ("changes", "pending", "before_push"))
            if not all(isinstance(d, dict) for d in (changes, pending, before_push)):
                raise StateFormatError("changes, pending and before_push must be objects")
            x, c, s, rng = (arrays[name] for name in _ARRAYS)
            extras = {name[6:]: a for name, a in arrays.items() if name.startswith("extra:")}
            return cls(step, events, changes, pending, before_push, x, c, s, rng, extras)
        except StateFormatError:
            raise
        except (struct.error, ValueError, KeyError, TypeError) as exc:  # (json's errors are ValueErrors)
            raise StateFormatError(f"malformed state record: {type(exc).__name__}: {exc}") from None


def fits(state: SimState, event_steps: Sequence[int], steps: int) -> bool:
    """Can ``state`` start the run whose replay document has ``set``/``push`` events at
    ``event_steps`` (in order) and ``steps`` control steps? Its step is within the run, the
    events it holds are the document's first ``state.events`` (all at or before its step)
    and the others come at or after it."""
    n, at = state.events, state.step
    if at > steps or n > len(event_steps):
        return False
    return all(s <= at for s in event_steps[:n]) and all(s >= at for s in event_steps[n:])


def latest_fitting(states: Sequence[SimState], event_steps: Sequence[int], steps: int) -> SimState | None:
    """Of ``states``, the one with the highest step that :func:`fits` the run (None: none)."""
    best: SimState | None = None
    for state in states:
        if fits(state, event_steps, steps) and (best is None or state.step > best.step):
            best = state
    return best
