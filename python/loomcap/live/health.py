"""Per-node health of ``loomcap live``: rates, drops, stale frames, disturbance, stuck and saturated sensors.

:class:`LiveState` takes off-body frames batch by batch (array operations
over the batch, no Python loop over frames or nodes) and keeps each node's
latest ``q_node→NED`` (w, x, y, z) and counters: fresh frames per second
over :data:`HEALTH_WINDOW_S`, frames lost on the link (gaps in a node's v2
sample numbers), stale frames, the magnetic-disturbance flag, the heading
correction at the last compass update (degrees), and the sensors the hub
reports stuck or saturated. A node is ``bad`` after :data:`BAD_AFTER_S`
without a fresh frame or with a stuck sensor, ``warn`` on drops, a
disturbance or a saturated sensor within the window; the link stalls after
:data:`STALL_AFTER_S` without a byte. Times s, monotonic. See
``docs/live.md``, "Node health".
"""

from __future__ import annotations

import time
from collections import deque
from typing import Any, Callable

import numpy as np

from loomcap import quaternion as quat
from loomcap.wire import offbody
from loomcap.live.hub_model import SENSORS

__all__ = ["HEALTH_WINDOW_S", "BAD_AFTER_S", "STALL_AFTER_S", "LiveState"]

#: Window of the packets-per-second count, s.
HEALTH_WINDOW_S = 1.0
#: A node with no fresh (non-stale) frame for this long is ``bad`` (red), s.
BAD_AFTER_S = 0.4
#: No byte from the source for this long is a stall, s.
STALL_AFTER_S = 0.5


def _vertical_twist_deg(q: np.ndarray) -> np.ndarray:
    """(N,) angle, degrees in [-180, 180), of the twist about NED z (down) of (N, 4) rotations in
    the earth frame: positive turns north toward east (a heading increase)."""
    angle = np.degrees(2.0 * np.arctan2(q[:, 3], q[:, 0]))
    return (angle + 180.0) % 360.0 - 180.0


def _previous_in_group(values: np.ndarray, groups: np.ndarray, carried: np.ndarray) -> np.ndarray:
    """For each element (stream order) the previous value of its group; the first of a group takes
    ``carried[group]``. ``groups`` are small non-negative ints."""
    order = np.argsort(groups, kind="stable")
    g = groups[order]
    v = values[order]
    first = np.ones(len(g), dtype=bool)
    first[1:] = g[1:] != g[:-1]
    previous_sorted = np.empty_like(v)
    previous_sorted[1:] = v[:-1]
    previous_sorted[first] = carried[g[first]]
    out = np.empty_like(v)
    out[order] = previous_sorted
    return out


class LiveState:
    """The latest orientation and the health of every node, fed batch by batch.

    Parameters
    ----------
    node_ids : iterable of int
        The layout's nodes (shown even before their first frame).
    clock : callable, optional
        Monotonic time in s (default :func:`time.monotonic`).

    Notes
    -----
    Each batch is processed with array operations over its frames and the
    nodes (per-node counters are arrays indexed by a node slot); no Python
    loop runs over frames or nodes.
    """

    def __init__(self, node_ids, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self.ids = np.zeros(0, dtype=np.int64)
        self._slot = np.full(256, -1, dtype=np.int64)
        self._columns: dict[str, np.ndarray] = {}
        self.last_sequence: int | None = None
        self.sequence_gaps = 0
        self.frames = 0
        self.last_data: float | None = None
        self.latest_emit: float | None = None
        self.latest_sample: int | None = None
        self.chart_drops = 0
        self.chart_heading: float | None = None
        self._history: deque = deque()  # (receive time s, fresh frames per slot, dropped per slot)
        self._add(np.asarray(list(node_ids), dtype=np.int64))

    _FIELDS = {"frames": 0, "stale": 0, "dropped": 0, "disturbed_frames": 0, "last_sample": -1,
               "last_fresh": np.nan, "last_disturbed": np.nan, "heading_step_deg": np.nan,
               "stuck": 0, "saturated": 0}  # the last two: bit masks over SENSORS

    def _add(self, new_ids: np.ndarray) -> None:
        new_ids = np.setdiff1d(np.unique(new_ids), self.ids)
        if not len(new_ids):
            return
        start = len(self.ids)
        self.ids = np.concatenate((self.ids, new_ids))
        self._slot[new_ids] = start + np.arange(len(new_ids))
        for name, default in self._FIELDS.items():
            dtype = np.int64 if isinstance(default, int) else np.float64
            extra = np.full(len(new_ids), default, dtype=dtype)
            self._columns[name] = np.concatenate((self._columns.get(name, np.zeros(0, dtype)), extra))
        grown = np.full((len(self.ids), 4), np.nan)
        if hasattr(self, "_q"):
            grown[:start] = self._q
        self._q = grown
        self._history = deque((t, np.pad(f, (0, len(new_ids))), np.pad(d, (0, len(new_ids))))
                              for t, f, d in self._history)

    @property
    def q(self) -> dict[int, np.ndarray]:
        """Latest ``q_node→NED`` (4,) of every node that has sent a frame, by ID."""
        known = np.all(np.isfinite(self._q), axis=1)
        return {int(i): self._q[k] for k, i in enumerate(self.ids) if known[k]}

    def reset_link(self) -> None:
        """A new link (reconnect, replay seek): sequence and sample numbers start afresh."""
        self.last_sequence = None
        self._columns["last_sample"][:] = -1

    def sensor_events(self, events) -> None:
        """Takes the hub's health events ``(sample, node ID, name)`` (stream order;
        names as :class:`loomcap.live.hub_model.SensorWatch` gives them): a node's sensor is stuck
        or saturated from its ``stuck-``/``saturated-`` event to the
        matching ``unstuck-``/``unsaturated-`` one."""
        events = list(events)
        if not events:
            return
        ids = np.asarray([e[1] for e in events], dtype=np.int64)
        if np.any(self._slot[ids] < 0):
            self._add(ids[self._slot[ids] < 0])
        c = self._columns
        for _sample, node, name in events:  # a few events a second at most
            kind, _, sensor = name.partition("-")
            if sensor not in SENSORS or kind not in ("stuck", "unstuck", "saturated", "unsaturated"):
                continue
            slot, bit = self._slot[node], 1 << SENSORS.index(sensor)
            column = "stuck" if kind.endswith("stuck") else "saturated"
            if kind.startswith("un"):
                c[column][slot] &= ~bit
            else:
                c[column][slot] |= bit

    def data_seen(self, now: float | None = None) -> None:
        """Bytes arrived (even if they held no complete frame yet)."""
        self.last_data = self.clock() if now is None else now

    def ingest(self, frames: np.ndarray, *, now: float | None = None, emit_wall: float | None = None) -> None:
        """Takes one batch of frames (:data:`loomcap.wire.offbody.RECORD_DTYPE`, stream order).

        ``emit_wall`` is the wall-clock time (s since the epoch) at which the
        newest sample of the batch left its source, for the latency stamp."""
        now = self.clock() if now is None else now
        self.last_data = now
        if emit_wall is not None:
            self.latest_emit = emit_wall
        if not len(frames):
            return
        c = self._columns
        ids = frames["node_id"].astype(np.int64)
        if np.any(self._slot[ids] < 0):
            self._add(ids[self._slot[ids] < 0])
        slots = self._slot[ids]
        n = len(self.ids)
        self.frames += len(frames)
        flags = frames["flags"]
        stale = (flags & offbody.FLAG_STALE) != 0
        disturbed = (flags & offbody.FLAG_MAGNETIC_DISTURBANCE) != 0
        compass = (flags & offbody.FLAG_COMPASS) != 0
        v2 = frames["version"] == 2
        if v2.any():
            seq = frames["sequence"][v2].astype(np.int64)
            previous = seq[0] - 1 if self.last_sequence is None else self.last_sequence
            steps = (np.diff(np.concatenate(([previous], seq))) - 1) % 65536
            self.sequence_gaps += int(steps[steps < 32768].sum())
            self.last_sequence = int(seq[-1])
        self.latest_sample = int(frames["sample"][-1])
        fresh = np.bincount(slots[~stale], minlength=n)
        c["frames"] += np.bincount(slots, minlength=n)
        c["stale"] += np.bincount(slots[stale], minlength=n)
        c["disturbed_frames"] += np.bincount(slots[disturbed], minlength=n)
        c["last_fresh"][fresh > 0] = now
        c["last_disturbed"][np.bincount(slots[disturbed], minlength=n) > 0] = now
        # frames lost on the link: gaps in each node's sample numbers (v2)
        samples = frames["sample"].astype(np.int64)
        before = _previous_in_group(samples, slots, c["last_sample"])
        step = samples - before
        lost = np.where(v2 & (before >= 0) & (step > 1) & (step < (1 << 20)), step - 1, 0)
        dropped = np.bincount(slots, weights=lost, minlength=n).astype(np.int64)
        c["dropped"] += dropped
        self.chart_drops += int(dropped.sum())
        last = np.full(n, -1, dtype=np.int64)
        np.maximum.at(last, slots, np.arange(len(frames)))
        seen = last >= 0
        numbered = seen & (np.bincount(slots[v2], minlength=n) > 0)
        c["last_sample"][numbered] = samples[last[numbered]]
        q = frames["quaternion"]
        # heading correction at each compass update: the rotation about the vertical (NED z) between
        # the node's previous orientation and this one, q ⊗ q_prev*; the estimate of the heading disturbance
        previous_index = _previous_in_group(np.arange(len(frames)), slots, np.full(n, -1, dtype=np.int64))
        q_prev = np.where((previous_index >= 0)[:, None], q[np.maximum(previous_index, 0)], self._q[slots])
        step_deg = _vertical_twist_deg(quat.multiply(q, quat.conjugate(q_prev)))
        self._q[seen] = q[last[seen]]
        chosen = compass & np.isfinite(step_deg)
        if chosen.any():
            last_step = np.full(n, -1, dtype=np.int64)
            np.maximum.at(last_step, slots[chosen], np.flatnonzero(chosen))
            has = last_step >= 0
            c["heading_step_deg"][has] = step_deg[last_step[has]]
            biggest = float(np.max(np.abs(step_deg[chosen])))
            self.chart_heading = biggest if self.chart_heading is None else max(self.chart_heading, biggest)
        self._history.append((now, fresh, dropped))

    def health(self, now: float | None = None) -> list[dict[str, Any]]:
        """Per node (ascending ID) its health.

        ``pps``: fresh (non-stale) frames received in the last
        :data:`HEALTH_WINDOW_S`, per s; ``dropped``: frames lost on the link
        (gaps in the node's sample numbers, v2), total; ``stale``: frames
        the hub marked stale (the node was missing on the bus), total;
        ``disturbed``: a magnetic-disturbance flag in the last window;
        ``heading_step_deg``: the heading correction at the node's last
        compass update, the twist about the vertical of ``q ⊗ q_prev*`` (an
        estimate of the heading disturbance: the compass disagreeing with
        the gyroscope's integration), degrees; ``stuck``, ``saturated``: the
        sensors (names of :data:`SENSORS`) the hub reports stuck or saturated
        now (:meth:`sensor_events`); ``state``: ``bad`` when no fresh frame
        came for :data:`BAD_AFTER_S` (or never) or a sensor is stuck (its
        readings carry no motion), ``warn`` when frames were dropped, a
        disturbance was flagged within the window or a sensor is saturated
        (its readings are clipped), else ``ok``; ``reasons``: why, one short
        phrase each (empty when ``ok``).
        """
        now = self.clock() if now is None else now
        while self._history and self._history[0][0] < now - HEALTH_WINDOW_S:
            self._history.popleft()
        n = len(self.ids)
        fresh = np.zeros(n, dtype=np.int64)
        drops = np.zeros(n, dtype=np.int64)
        for _t, f, d in self._history:  # one entry per batch of the last second
            fresh += f
            drops += d
        c = self._columns
        age = now - c["last_fresh"]
        disturbed = now - c["last_disturbed"] <= HEALTH_WINDOW_S
        stuck, saturated = c["stuck"], c["saturated"]
        silent = ~(age <= BAD_AFTER_S)
        state = np.where(silent | (stuck != 0), "bad",
                         np.where((drops > 0) | disturbed | (saturated != 0), "warn", "ok"))
        out = []
        for k in np.argsort(self.ids):
            step = c["heading_step_deg"][k]
            stuck_names = [name for b, name in enumerate(SENSORS) if int(stuck[k]) >> b & 1]
            saturated_names = [name for b, name in enumerate(SENSORS) if int(saturated[k]) >> b & 1]
            reasons = [f"{name} stuck" for name in stuck_names] + [f"{name} saturated" for name in saturated_names]
            if silent[k]:
                reasons.insert(0, "no fresh frame" if not np.isfinite(age[k])
                               else f"no fresh frame for {float(age[k]):.1f} s")
            if drops[k] > 0:
                reasons.append(f"{int(drops[k])} frames dropped in the last {HEALTH_WINDOW_S:g} s")
            if disturbed[k]:
                reasons.append("magnetic disturbance")
            out.append({"id": int(self.ids[k]), "state": str(state[k]), "pps": round(float(fresh[k]) / HEALTH_WINDOW_S, 1),
                        "frames": int(c["frames"][k]), "dropped": int(c["dropped"][k]), "stale": int(c["stale"][k]),
                        "disturbed": bool(disturbed[k]), "disturbed_frames": int(c["disturbed_frames"][k]),
                        "heading_step_deg": None if not np.isfinite(step) else round(float(step), 2),
                        "age_s": None if not np.isfinite(age[k]) else round(float(age[k]), 3),
                        "stuck": stuck_names, "saturated": saturated_names, "reasons": reasons})
        return out

    def link(self, now: float | None = None) -> dict[str, Any]:
        """The link's state: frames, sequence gaps, whether it stalled."""
        now = self.clock() if now is None else now
        age = None if self.last_data is None else now - self.last_data
        return {"frames": self.frames, "sequence_gaps": self.sequence_gaps,
                "data_age_s": None if age is None else round(age, 3),
                "stalled": age is None or age > STALL_AFTER_S}

    def take_chart(self) -> dict[str, Any]:
        """The strip chart's point since the last call: drops and the largest heading step."""
        point = {"drops": self.chart_drops,
                 "heading_disturbance_deg": None if self.chart_heading is None else round(self.chart_heading, 2)}
        self.chart_drops = 0
        self.chart_heading = None
        return point
