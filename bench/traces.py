"""Reading CAN traces back through the DBC: what the HIL checks and ``umarm hil`` look at.

Every frame is decoded by cantools from ``dbc/umarm.dbc`` (``dbc.protocol``); node frames in the host's
trace also pass the same checking receiver the host uses (CRC, alive counter, ranges), so "the measured
pressure the host saw" means the frames the host accepted, never a corrupted one it threw away.

No assertions here: the tests decide what is acceptable; this module only says what happened. Times
are each trace's own (seconds from its first frame); :func:`clock_offset` maps one onto the other.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np

from dbc.e2e import alive_delta
from dbc.names import N_NODES, NodeState, slot_muscle
from dbc.protocol import Protocol, load_protocol


@dataclass(frozen=True)
class TraceFrame:
    t: float
    frame_id: int
    name: str  # DBC message name ("" for an error frame or an unknown ID)
    kind: str  # NODE_STATUS, NODE_HEARTBEAT, NODE_EMCY, HOST_TARGETS, HOST_SYNC, ... ("" as name)
    node: int | None  # nn for NODE_* messages
    rx: bool
    error: bool
    data: bytes
    signals: dict[str, float | int] | None  # decoded (None: error frame, unknown ID, undecodable)
    accepted: bool  # passed the receive checks of a fresh receiver reading this trace in order


def host_ids(proto: Protocol) -> frozenset[int]:
    """IDs the host sends (DBC senders): on udp_multicast a host's trace also holds their echoes."""
    return frozenset(m.frame_id for m in proto.messages if m.senders == ["HOST"])


def read_trace(path: Path, proto: Protocol | None = None,
               rejected: dict[tuple[str, str], int] | None = None,
               error_frames_rx: bool = True) -> list[TraceFrame]:
    """Every frame of an ASC trace, decoded. Received frames go through one checking receiver (the
    host's view of a host trace); sent frames are decoded as they are (the sender made them).
    ``rejected`` (if given) receives that receiver's (message, reason) -> count.
    ``error_frames_rx``: ASC writes error frames without a direction (they read back as Rx); False for
    a trace that only holds error frames its writer sent (the bench's)."""
    proto = proto or load_protocol()
    rx = proto.receiver()
    out: list[TraceFrame] = []
    for m in can.ASCReader(str(path)):
        data = bytes(m.data)
        if m.is_error_frame:
            if error_frames_rx:
                rx.receive(m)
            out.append(TraceFrame(m.timestamp, m.arbitration_id, "", "", None, error_frames_rx, True, data,
                                  None, False))
            continue
        try:
            msg = proto.message(m.arbitration_id)
        except Exception:  # an unknown ID is data here, not an error of the reader
            out.append(TraceFrame(m.timestamp, m.arbitration_id, "", "", None, bool(m.is_rx), False, data,
                                  None, False))
            continue
        kind, idx = proto.kind_and_index(msg.name)
        try:
            signals = dict(msg.decode(data, decode_choices=False))
        except Exception:  # a corrupted frame may not decode; the receiver counts it
            signals = None
        accepted = rx.receive(m) is not None if m.is_rx else True
        node = idx if kind.startswith("NODE_") else None
        out.append(TraceFrame(m.timestamp, m.arbitration_id, msg.name, kind, node, bool(m.is_rx), False,
                              data, signals, accepted))
    if rejected is not None:
        rejected.update(rx.rejected)
    return out


def host_view(frames: Iterable[TraceFrame]) -> list[TraceFrame]:
    """The node frames a host trace received (its own echoes, if any slipped through, removed)."""
    own = host_ids(load_protocol())
    return [f for f in frames if f.rx and (f.error or f.frame_id not in own)]


def sent(frames: Iterable[TraceFrame], kind: str | None = None) -> list[TraceFrame]:
    return [f for f in frames if not f.rx and (kind is None or f.kind == kind)]


# -- pressures -------------------------------------------------------------------------------------
def commanded_range_kpa(frames: Iterable[TraceFrame]) -> tuple[np.ndarray, np.ndarray]:
    """Per muscle (0..23), the lowest and highest target the host commanded (kPa; NaN: never)."""
    lo, hi = np.full(N_NODES, np.nan), np.full(N_NODES, np.nan)
    for f in frames:
        if f.rx or f.kind != "HOST_TARGETS" or f.signals is None:
            continue
        for key, v in f.signals.items():
            i = slot_muscle(f.name, key) if key.startswith("target_") else None
            if i is not None:
                lo[i] = np.fmin(lo[i], float(v))
                hi[i] = np.fmax(hi[i], float(v))
    return lo, hi


def measured_max_kpa(frames: Iterable[TraceFrame]) -> np.ndarray:
    """Per muscle, the highest status pressure (kPa) the host accepted (NaN: none)."""
    out = np.full(N_NODES, np.nan)
    for f in frames:
        if f.rx and f.kind == "NODE_STATUS" and f.accepted and f.signals is not None and f.node:
            out[f.node - 1] = np.fmax(out[f.node - 1], float(f.signals["pressure"]))
    return out


# -- times -----------------------------------------------------------------------------------------
def first_sent(frames: Sequence[TraceFrame], name: str, after: float = -np.inf) -> float | None:
    ts = [f.t for f in frames if not f.rx and f.name == name and f.t >= after]
    return ts[0] if ts else None


def last_status(frames: Sequence[TraceFrame], node: int, before: float) -> float | None:
    """Time of the node's last accepted status frame before ``before``."""
    ts = [f.t for f in frames if f.rx and f.kind == "NODE_STATUS" and f.node == node and f.accepted
          and f.t < before]
    return ts[-1] if ts else None


def states_after(frames: Sequence[TraceFrame], t: float, kinds: tuple[str, ...] = ("NODE_STATUS",
                 "NODE_HEARTBEAT")) -> dict[int, list[str]]:
    """Per node, the states its (decodable) status and heartbeat frames reported after ``t``."""
    out: dict[int, list[str]] = {n: [] for n in range(1, N_NODES + 1)}
    for f in frames:
        if f.t > t and f.kind in kinds and f.signals is not None and f.node is not None:
            s = int(f.signals["state"])
            out[f.node].append(NodeState(s).name if s in NodeState._value2member_map_ else str(s))
    return out


def clock_offset(host_rx: Sequence[TraceFrame], bench_tx: Sequence[TraceFrame]) -> float | None:
    """host time - bench time for the same frames (median over the node frames both traces hold).

    The host's received node frames are a contiguous run of what the bench sent (the harness checks
    that); matching on (ID, bytes) over the first 200 frames (before any scheduled fault) gives the
    pairing, so a later flood the transport could not carry does not spoil it."""
    if not host_rx or not bench_tx:
        return None
    key = (host_rx[0].frame_id, host_rx[0].data, host_rx[0].error)
    for i, b in enumerate(bench_tx):
        if (b.frame_id, b.data, b.error) == key:
            n = min(len(host_rx), len(bench_tx) - i, 200)
            pairs = [(h.t - bench_tx[i + j].t) for j, h in enumerate(host_rx[:n])
                     if (h.frame_id, h.data) == (bench_tx[i + j].frame_id, bench_tx[i + j].data)]
            if len(pairs) == n:
                return float(np.median(pairs))
    return None


# -- accounting ------------------------------------------------------------------------------------
def counter_gaps(frames: Iterable[TraceFrame], proto: Protocol | None = None) -> tuple[int, int, int]:
    """(skips, frames missing, frames missing before an accepted frame) in the alive counters of the
    given frames, per frame ID in order.

    A missing run shorter than 16 frames shows as one gap of that many counts. A gap within the
    message's DBC MaxDeltaCounter is accepted by the host's receiver (OK_SOME_LOST: the missing frames
    counted as lost); a longer one makes it reject the frame after it (``counter_skip``). So skips =
    the host's counter skips, and the third figure = the frames the host counted lost."""
    proto = proto or load_protocol()
    last: dict[int, int] = {}
    skips = missing = accepted_gap = 0
    for f in frames:
        if f.signals is None or "alive" not in f.signals:
            continue
        alive = int(f.signals["alive"])
        prev = last.get(f.frame_id)
        last[f.frame_id] = alive
        if prev is not None:
            delta = alive_delta(prev, alive)
            if delta > 1:
                missing += delta - 1
                if delta <= proto.max_delta_counter(f.frame_id):
                    accepted_gap += delta - 1
                else:
                    skips += 1
    return skips, missing, accepted_gap


def missing_status_runs(frames: Sequence[TraceFrame]) -> dict[int, int]:
    """Per node, the longest run of host cycles (HOST_SYNC to HOST_SYNC) without an accepted status.

    What the host's "lost after n cycles" rule acts on, recomputed from its own trace: a run of n or
    more must end in a stop (go-safe), a run well below n must not."""
    syncs = [f.t for f in frames if not f.rx and f.name == "HOST_SYNC"]
    if len(syncs) < 2:
        return {}
    edges = np.asarray(syncs)
    got = np.zeros((N_NODES, len(edges)), bool)
    for f in frames:
        if f.rx and f.kind == "NODE_STATUS" and f.accepted and f.node is not None:
            k = int(np.searchsorted(edges, f.t, side="right")) - 1
            if k >= 0:
                got[f.node - 1, k] = True
    out: dict[int, int] = {}
    for n in range(N_NODES):
        row = got[n, : len(edges) - 1]  # the last interval is still open at the end of the trace
        heard = np.flatnonzero(row)
        if heard.size == 0:
            out[n + 1] = 0
            continue
        row = row[heard[0]:]  # from the first status on (start-up waits for nodes by state)
        best = run = 0
        for ok in row:
            run = 0 if ok else run + 1
            best = max(best, run)
        out[n + 1] = best
    return out
