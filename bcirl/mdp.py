"""Tabular MDPs, batches of them, compact features and demonstrations.

Axis conventions (checked at entry, used everywhere in ``bcirl``):

* transitions: successor lists ``successors[s, a, k]`` (int32) with
  ``log_prob[s, a, k]`` = log P(s' = successors[s, a, k] | s, a); padding
  entries have ``log_prob = -inf`` and ``successors = s``.
* features: ``phi_t(s, a)`` of an MDP ``b`` at time ``t`` is the sum of
  ``n_groups`` indicator features ``indicator[b, t, s, a, g]`` (a feature index,
  ``-1`` for none) and ``n_dense`` real features ``dense[b, t, s, a, d]`` that
  occupy the feature indices ``n_indicator + d``. The ``b`` and ``t`` axes may
  have size 1, meaning "the same for every MDP" / "time-invariant".
* reward of a cluster with weights ``theta[k]``: ``r_t(s, a) = gamma**t *
  theta . phi_t(s, a)``; with ``gamma = 1`` this is the plain finite-horizon
  MaxEnt model, otherwise the paper's discounted feature counts (Eq. 2).
* demonstrations: ``states[i, t]`` for ``t = 0..T_i`` and ``actions[i, t]`` for
  ``t = 0..T_i - 1``, padded with ``-1``; ``lengths[i] = T_i`` actions.

A batch holds one finite-horizon MDP per demonstration. They share the state
and action sets, the transitions and the feature definitions; each has its own
features (its own traffic), start state and horizon. A single shared MDP is
the special case of features with a ``b`` axis of size 1.

Windowed demonstrations. A demonstration may instead be a chain of *windows*:
consecutive finite-horizon MDPs, each starting at the state the demonstration
was observed in (the kinematic driving MDP cuts long demonstrations this way,
docs/ARCHITECTURE.md). ``segments[i]:segments[i + 1]`` are then the windows of
demonstration ``i`` in both the batch and the demonstrations; its
log-likelihood, log partition function and feature counts are the sums over
its windows. ``n_mdps`` and ``n_demos`` count demonstrations; the per-window
arrays (``start_state``, ``horizon``, ``features``, ``states``, ``actions``,
``lengths``) have one row per window, and :meth:`MDPBatch.flat` /
:meth:`Demonstrations.flat` give the windows as demonstrations of their own.
Without ``segments`` every window is a demonstration.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from bcirl import _kernels


def _check_segments(segments: np.ndarray | None, n_rows: int) -> np.ndarray | None:
    """Validate a window pointer ``[n_units + 1]`` over ``n_rows`` windows."""
    if segments is None:
        return None
    seg = np.ascontiguousarray(segments, dtype=np.int64).reshape(-1)
    if seg.shape[0] < 1 or seg[0] != 0 or seg[-1] != n_rows:
        raise ValueError(f"segments must run from 0 to {n_rows} windows")
    if np.any(np.diff(seg) < 1):
        raise ValueError("every demonstration needs at least one window")
    return seg


def segment_rows(segments: np.ndarray | None, idx: np.ndarray) -> tuple:
    """Windows of demonstrations ``idx`` and their new pointer.

    Returns:
        ``(rows [n_windows], new_segments [len(idx) + 1] or None)``.
    """
    idx = np.asarray(idx, dtype=np.int64).reshape(-1)
    if segments is None:
        return idx, None
    counts = segments[idx + 1] - segments[idx]
    new = np.zeros(idx.shape[0] + 1, dtype=np.int64)
    np.cumsum(counts, out=new[1:])
    return _ranges(segments[idx], segments[idx + 1]), new


def _every_row(rows: np.ndarray, n: int) -> bool:
    """``rows`` is ``0..n - 1`` in order (a subset of everything)."""
    return rows.shape[0] == n and bool(np.all(rows == np.arange(n)))


def consecutive_slots(sizes: np.ndarray) -> np.ndarray:
    """int64 ``[n, 2]`` ``(first, end)`` of blocks of ``sizes`` laid end to end.

    The :attr:`Features.slots` of MDPs whose slots follow each other in order.
    """
    ptr = np.zeros(len(sizes) + 1, dtype=np.int64)
    np.cumsum(sizes, out=ptr[1:])
    return np.stack([ptr[:-1], ptr[1:]], axis=1)


def _ranges(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """int64 ``concatenate([arange(lo[i], hi[i]) for i])``, without a loop."""
    counts = np.asarray(hi, dtype=np.int64) - lo
    ends = np.cumsum(counts)
    return np.repeat(lo - (ends - counts), counts) + np.arange(int(ends[-1:].sum()))


@dataclass(frozen=True)
class Transitions:
    """Sparse transition model shared by every MDP of a batch.

    Attributes:
        successors: int32 ``[n_states, n_actions, max_successors]``.
        log_prob: float64 ``[n_states, n_actions, max_successors]``, log
            probabilities; each ``(s, a)`` row log-sums to 0.
        prob: derived, ``exp(log_prob)``.
    """

    successors: np.ndarray
    log_prob: np.ndarray
    #: derived: ``exp(log_prob)``, computed once (the kernels take it on
    #: every pass)
    prob: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        succ = np.ascontiguousarray(self.successors, dtype=np.int32)
        logp = np.ascontiguousarray(self.log_prob, dtype=np.float64)
        if succ.ndim != 3 or succ.shape != logp.shape:
            raise ValueError(
                f"successors {succ.shape} and log_prob {logp.shape} must be equal 3-D"
            )
        n_states = succ.shape[0]
        if succ.size and (succ.min() < 0 or succ.max() >= n_states):
            raise ValueError("successor index outside [0, n_states)")
        with np.errstate(divide="ignore"):
            total = np.logaddexp.reduce(logp, axis=2)
        if not np.allclose(total, 0.0, atol=1e-9):
            raise ValueError("transition probabilities of some (s, a) do not sum to 1")
        object.__setattr__(self, "successors", succ)
        object.__setattr__(self, "log_prob", logp)
        object.__setattr__(self, "prob", np.exp(logp))

    @property
    def n_states(self) -> int:
        return int(self.successors.shape[0])

    @property
    def n_actions(self) -> int:
        return int(self.successors.shape[1])

    @classmethod
    def from_dense(cls, p_sas: np.ndarray, atol: float = 0.0) -> Transitions:
        """Build successor lists from a dense ``P[s, a, s']`` array.

        Args:
            p_sas: ``[n_states, n_actions, n_states]`` probabilities.
            atol: entries at or below this are dropped (then rows renormalised).

        Returns:
            The sparse transitions.
        """
        p_sas = np.asarray(p_sas, dtype=np.float64)
        if p_sas.ndim != 3 or p_sas.shape[0] != p_sas.shape[2]:
            raise ValueError(f"P must be [S, A, S], got {p_sas.shape}")
        keep = p_sas > atol
        n_succ = int(keep.sum(axis=2).max(initial=1))
        n_states, n_actions, _ = p_sas.shape
        succ = np.repeat(
            np.arange(n_states, dtype=np.int32)[:, None, None], n_actions, 1
        )
        succ = np.repeat(succ, n_succ, axis=2)
        logp = np.full((n_states, n_actions, n_succ), -np.inf)
        for s in range(n_states):
            for a in range(n_actions):
                idx = np.flatnonzero(keep[s, a])
                probs = p_sas[s, a, idx]
                succ[s, a, : len(idx)] = idx
                logp[s, a, : len(idx)] = np.log(probs / probs.sum())
        return cls(succ, logp)

    def to_dense(self) -> np.ndarray:
        """Dense ``P[s, a, s']`` (for small problems and reference code)."""
        n_states, n_actions, _ = self.successors.shape
        p_sas = np.zeros((n_states, n_actions, n_states))
        s_idx, a_idx, _ = np.indices(self.successors.shape)
        np.add.at(p_sas, (s_idx, a_idx, self.successors), self.prob)
        return p_sas

    def to_sparse(self) -> sp.csr_matrix:
        """``P`` as a CSR matrix of shape ``[n_states * n_actions, n_states]``."""
        n_states, n_actions, n_succ = self.successors.shape
        rows = np.repeat(np.arange(n_states * n_actions), n_succ)
        prob = self.prob.ravel()
        keep = prob > 0
        return sp.csr_matrix(
            (prob[keep], (rows[keep], self.successors.ravel()[keep])),
            shape=(n_states * n_actions, n_states),
        )


@dataclass(frozen=True)
class Features:
    """State-action features: indicator groups plus dense real features.

    Attributes:
        indicator: int8/int16/int32 ``[B|1, T|1, n_states, n_actions, n_groups]``,
            the index of the feature that is 1 (``-1`` for none); the small
            integer types are kept as given to save memory.
        dense: float64 ``[B|1, T|1, n_states, n_actions, n_dense]``; dense
            feature ``d`` has index ``n_indicator + d``.
        n_indicator: number of indicator features (indices ``0..n_indicator-1``).
        names: one name per feature (``n_indicator + n_dense`` of them).
        rows: ``None``, or int64 ``[n]``: MDP ``b``'s features are at batch row
            ``rows[b]`` of the arrays whose batch axis is not 1. A batch's
            :meth:`MDPBatch.subset` is such a view on its arrays, with no copy;
            a pickled view holds only its own rows.
        slots: ``None`` (the indicators are indexed by state, as above), or
            int64 ``[n, 2]``: the indicators are kept for the reachable rows
            only (*by slot*, docs/ARCHITECTURE.md, "Features by slot"), as
            ``[1, 1, n_slots, n_actions, n_groups]``. MDP ``b``'s reachable
            ``(t, s)`` row number ``k`` of its levels ``t < H_b`` (the order of
            :func:`bcirl._kernels.reachable_levels`, the slots of a stored
            policy) has its indicators at ``slots[b, 0] + k``, up to
            ``slots[b, 1]``. The dense features stay indexed by state.
    """

    indicator: np.ndarray
    dense: np.ndarray
    n_indicator: int
    names: tuple[str, ...] = ()
    rows: np.ndarray | None = None
    slots: np.ndarray | None = None

    def __post_init__(self) -> None:
        ind = np.asarray(self.indicator)
        if ind.ndim != 5:
            raise ValueError(f"indicator must be 5-D [B, T, S, A, G], got {ind.shape}")
        if not np.issubdtype(ind.dtype, np.integer):
            raise ValueError("indicator features must be integer indices")
        if ind.dtype not in (np.int8, np.int16, np.int32):
            ind = ind.astype(np.int32)
        ind = np.ascontiguousarray(ind)
        dense = np.ascontiguousarray(self.dense, dtype=np.float64)
        if dense.ndim != 5:
            raise ValueError(f"dense must be 5-D [B, T, S, A, D], got {dense.shape}")
        if self.slots is None and dense.shape[2:4] != ind.shape[2:4]:
            raise ValueError("indicator and dense features disagree on (S, A)")
        if self.slots is not None:
            slots = np.ascontiguousarray(self.slots, dtype=np.int64)
            if ind.shape[:2] != (1, 1) or dense.shape[3] != ind.shape[3]:
                raise ValueError(
                    "indicators by slot are [1, 1, n_slots, A, G], with the "
                    f"dense features' A; got {ind.shape} and {dense.shape}"
                )
            if slots.ndim != 2 or slots.shape[1] != 2:
                raise ValueError(f"slots must be [n, 2], got {slots.shape}")
            if slots.size and (
                slots.min() < 0
                or slots.max() > ind.shape[2]
                or np.any(slots[:, 1] < slots[:, 0])
            ):
                raise ValueError(f"slots outside [0, {ind.shape[2]}]")
            object.__setattr__(self, "slots", slots)
        if ind.size and (ind.min() < -1 or ind.max() >= self.n_indicator):
            raise ValueError("indicator index outside [-1, n_indicator)")
        if not np.all(np.isfinite(dense)):
            raise ValueError("dense features must be finite")
        names = tuple(self.names) or tuple(
            f"f{k}" for k in range(self.n_indicator + dense.shape[4])
        )
        if len(names) != self.n_indicator + dense.shape[4]:
            raise ValueError("one feature name per feature is needed")
        object.__setattr__(self, "indicator", ind)  # int8/16/32 kept: memory
        object.__setattr__(self, "dense", dense)
        object.__setattr__(self, "names", names)
        if self.rows is not None:
            rows = np.ascontiguousarray(self.rows, dtype=np.int64).reshape(-1)
            n_rows = max(ind.shape[0], dense.shape[0])
            if rows.size and (rows.min() < 0 or rows.max() >= n_rows):
                raise ValueError(f"feature rows outside [0, {n_rows})")
            object.__setattr__(self, "rows", rows)

    @property
    def n_features(self) -> int:
        return self.n_indicator + int(self.dense.shape[4])

    def row_map(self, n_mdps: int) -> np.ndarray:
        """int64 ``[n_mdps, 3]``: each MDP's rows of ``indicator`` and ``dense``.

        Columns: the batch row of ``indicator`` and of ``dense`` (a shared
        array, batch axis 1, is row 0 for every MDP), and the MDP's first
        slot (``-1``: indicators by state). The kernels read MDP ``b``'s
        indicators of reachable row ``j`` at state ``reach[j]``, or at slot
        ``out[b, 2] + j - (the MDP's first row)``.
        """
        out = np.zeros((n_mdps, 3), dtype=np.int64)
        own = self.rows if self.rows is not None else np.arange(n_mdps)
        for col, arr in enumerate((self.indicator, self.dense)):
            if arr.shape[0] > 1:
                out[:, col] = own
        out[:, 2] = -1 if self.slots is None else self.slots[:, 0]
        return out

    def take(self, idx: np.ndarray) -> Features:
        """The features of MDPs ``idx``: a view on these arrays (no copy, no checks)."""
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        view = object.__new__(Features)
        for name in ("indicator", "dense", "n_indicator", "names"):
            object.__setattr__(view, name, getattr(self, name))
        if max(self.indicator.shape[0], self.dense.shape[0]) == 1:
            rows = None  # shared by every MDP: nothing to select
        else:
            rows = self.rows[idx] if self.rows is not None else idx.copy()
        object.__setattr__(view, "rows", rows)
        object.__setattr__(
            view, "slots", None if self.slots is None else self.slots[idx]
        )
        return view

    def compact(self) -> Features:
        """These features with arrays of their own rows only (a copy of a view).

        Features by slot keep their MDPs' slots, in MDP order.
        """
        ind, slots = self.indicator, self.slots
        if slots is not None:
            size = slots[:, 1] - slots[:, 0]
            if np.array_equal(slots[:, 0], np.cumsum(size) - size) and (
                size.sum() == ind.shape[2]
            ):
                own_ind = ind  # already its own slots, in order
            else:
                own_ind = ind[:, :, _ranges(slots[:, 0], slots[:, 1])]
            slots = consecutive_slots(size)
        elif self.rows is None:
            return self
        else:
            own_ind = ind if ind.shape[0] == 1 else ind[self.rows]
        return Features(
            own_ind, self.own_dense(), self.n_indicator, self.names, slots=slots
        )

    def own_dense(self) -> np.ndarray:
        """The dense features of these MDPs only (a view's rows, copied)."""
        dense = self.dense
        if self.rows is None or dense.shape[0] == 1:
            return dense
        return dense[self.rows]

    def __reduce__(self):
        # a view travels as its own rows, not its parent's whole arrays
        own = self.compact()
        return (
            Features,
            (own.indicator, own.dense, own.n_indicator, own.names, None, own.slots),
        )

    @classmethod
    def from_dense_array(cls, phi: np.ndarray, names: tuple[str, ...] = ()) -> Features:
        """Wrap a dense ``phi[B|1, T|1, S, A, K]`` array as ``K`` dense features."""
        phi = np.asarray(phi, dtype=np.float64)
        if phi.ndim == 3:
            phi = phi[None, None]
        ind = np.full(phi.shape[:4] + (0,), -1, dtype=np.int32)
        return cls(ind, phi, 0, names)

    def to_dense_array(self, b: int = 0) -> np.ndarray:
        """Dense ``phi[T|1, S, A, K]`` of MDP ``b`` (small problems only).

        Features by slot need their batch's levels:
        :meth:`MDPBatch.dense_features`.
        """
        if self.slots is not None:
            raise ValueError(
                "features by slot have no dense form of their own: "
                "use MDPBatch.dense_features(b)"
            )
        own = b if self.rows is None else int(self.rows[b])
        ind = self.indicator[own if self.indicator.shape[0] > 1 else 0]
        dense = self.dense[own if self.dense.shape[0] > 1 else 0]
        n_t = max(ind.shape[0], dense.shape[0])
        phi = np.zeros((n_t,) + ind.shape[1:3] + (self.n_features,))
        ind = np.broadcast_to(ind, (n_t,) + ind.shape[1:])
        for g in range(ind.shape[3]):
            k = ind[..., g]
            t_i, s_i, a_i = np.nonzero(k >= 0)
            np.add.at(phi, (t_i, s_i, a_i, k[t_i, s_i, a_i]), 1.0)
        phi[..., self.n_indicator :] += dense
        return phi


@dataclass(frozen=True)
class Demonstrations:
    """State-action sequences, one per MDP (window) of a batch.

    Attributes:
        states: int64 ``[n_windows, max_len + 1]``, padded with ``-1``.
        actions: int64 ``[n_windows, max_len]``, padded with ``-1``.
        lengths: int64 ``[n_windows]``, the number of actions ``T_i >= 1``.
        segments: ``None`` (every row a demonstration) or int64
            ``[n_demos + 1]``, the windows of each demonstration (module
            docstring).
    """

    states: np.ndarray
    actions: np.ndarray
    lengths: np.ndarray
    segments: np.ndarray | None = None

    def __post_init__(self) -> None:
        states = np.ascontiguousarray(self.states, dtype=np.int64)
        actions = np.ascontiguousarray(self.actions, dtype=np.int64)
        lengths = np.ascontiguousarray(self.lengths, dtype=np.int64)
        if states.ndim != 2 or actions.ndim != 2 or lengths.ndim != 1:
            raise ValueError("states, actions must be 2-D and lengths 1-D")
        n = lengths.shape[0]
        if states.shape[0] != n or actions.shape[0] != n:
            raise ValueError("states, actions and lengths disagree on n_demos")
        if states.shape[1] != actions.shape[1] + 1:
            raise ValueError("states needs one more column than actions")
        if n and (lengths.min() < 1 or lengths.max() > actions.shape[1]):
            raise ValueError("every demonstration needs 1..max_len actions")
        cols = np.arange(actions.shape[1])
        valid = cols[None, :] < lengths[:, None]
        if np.any(actions[valid] < 0) or np.any(states[:, :-1][valid] < 0):
            raise ValueError(
                "demonstration steps must have non-negative states/actions"
            )
        if np.any(states[np.arange(n), lengths] < 0):
            raise ValueError("each demonstration needs its final state")
        object.__setattr__(self, "states", states)
        object.__setattr__(self, "actions", actions)
        object.__setattr__(self, "lengths", lengths)
        object.__setattr__(self, "segments", _check_segments(self.segments, n))

    @property
    def n_demos(self) -> int:
        """Number of demonstrations (windows are summed per demonstration)."""
        if self.segments is not None:
            return int(self.segments.shape[0] - 1)
        return int(self.lengths.shape[0])

    @property
    def steps(self) -> np.ndarray:
        """int64 ``[n_demos]``: actions of each demonstration, all windows."""
        if self.segments is None:
            return self.lengths
        return np.add.reduceat(self.lengths, self.segments[:-1])

    def flat(self) -> Demonstrations:
        """Every window as a demonstration of its own."""
        if self.segments is None:
            return self
        return Demonstrations(self.states, self.actions, self.lengths)

    @classmethod
    def from_lists(
        cls, state_seqs: list[np.ndarray], action_seqs: list[np.ndarray]
    ) -> Demonstrations:
        """Pad ragged sequences (``len(states) == len(actions) + 1``)."""
        if len(state_seqs) != len(action_seqs):
            raise ValueError("one state sequence per action sequence is needed")
        lengths = np.array([len(a) for a in action_seqs], dtype=np.int64)
        max_len = int(lengths.max(initial=1))
        states = np.full((len(lengths), max_len + 1), -1, dtype=np.int64)
        actions = np.full((len(lengths), max_len), -1, dtype=np.int64)
        for i, (s_seq, a_seq) in enumerate(zip(state_seqs, action_seqs, strict=True)):
            if len(s_seq) != len(a_seq) + 1:
                raise ValueError(f"demo {i}: need len(states) == len(actions) + 1")
            states[i, : len(s_seq)] = s_seq
            actions[i, : len(a_seq)] = a_seq
        return cls(states, actions, lengths)

    def subset(self, idx: np.ndarray) -> Demonstrations:
        """The demonstrations at ``idx`` (with all their windows); all: these."""
        rows, seg = segment_rows(self.segments, idx)
        if _every_row(rows, self.lengths.shape[0]):
            return self
        return Demonstrations(
            self.states[rows], self.actions[rows], self.lengths[rows], seg
        )


@dataclass(frozen=True)
class MDPBatch:
    """One finite-horizon MDP per demonstration, sharing states and actions.

    Attributes:
        transitions: the shared sparse transition model.
        features: per-MDP (or shared) time-indexed features.
        start_state: int64 ``[n_windows]``.
        horizon: int64 ``[n_windows]``, number of decisions ``H_b >= 1``.
        discount: ``gamma`` in ``(0, 1]``; rewards at time ``t`` are scaled by
            ``gamma**t``.
        reach: derived; the states reachable from each start at each time
            (see :func:`bcirl._kernels.reachable_levels`).
        segments: ``None`` (every window is an MDP of its own) or int64
            ``[n_mdps + 1]``, the windows of each demonstration's MDP (module
            docstring).
    """

    transitions: Transitions
    features: Features
    start_state: np.ndarray
    horizon: np.ndarray
    discount: float = 1.0
    reach: tuple[np.ndarray, np.ndarray, np.ndarray] = field(
        default=None,
        repr=False,
        compare=False,  # type: ignore[assignment]
    )
    segments: np.ndarray | None = None
    #: derived: int64 ``[n_windows, 2]``, each window's batch row of the
    #: indicator and of the dense features (:meth:`Features.row_map`)
    feature_rows: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        start = np.ascontiguousarray(self.start_state, dtype=np.int64).reshape(-1)
        horizon = np.ascontiguousarray(self.horizon, dtype=np.int64).reshape(-1)
        if horizon.shape == (1,) and start.shape[0] > 1:
            horizon = np.repeat(horizon, start.shape[0])
        if start.shape != horizon.shape:
            raise ValueError("start_state and horizon need one entry per MDP")
        n_states, n_actions = self.transitions.n_states, self.transitions.n_actions
        if self.features.dense.shape[2:4] != (n_states, n_actions) or (
            self.features.slots is None
            and self.features.indicator.shape[2:4] != (n_states, n_actions)
        ):
            raise ValueError(
                f"features are for {self.features.dense.shape[2:4]} "
                f"(S, A), transitions for {(n_states, n_actions)}"
            )
        if start.size and (start.min() < 0 or start.max() >= n_states):
            raise ValueError("start state outside [0, n_states)")
        if horizon.size and horizon.min() < 1:
            raise ValueError("every horizon must be >= 1")
        if self.features.slots is not None and (
            self.features.slots.shape[0] != start.shape[0]
        ):
            raise ValueError("the features' slots need one row per MDP")
        if self.features.rows is not None:
            if self.features.rows.shape[0] != start.shape[0]:
                raise ValueError("the features' rows need one row per MDP")
        elif self.features.indicator.shape[0] not in (1, start.shape[0]) or (
            self.features.dense.shape[0] not in (1, start.shape[0])
        ):
            raise ValueError("features need a batch axis of size 1 or n_mdps")
        for arr in (self.features.indicator, self.features.dense):
            if arr.shape[1] not in (1,) and arr.shape[1] < horizon.max(initial=1):
                raise ValueError("time-indexed features are shorter than the horizon")
        if not 0.0 < float(self.discount) <= 1.0:
            raise ValueError("discount must be in (0, 1]")
        object.__setattr__(self, "start_state", start)
        object.__setattr__(self, "horizon", horizon)
        object.__setattr__(self, "discount", float(self.discount))
        object.__setattr__(
            self, "segments", _check_segments(self.segments, start.shape[0])
        )
        if self.reach is None:
            reach = _kernels.reachable_levels(
                self.transitions.successors, self.transitions.log_prob, start, horizon
            )
            object.__setattr__(self, "reach", reach)
        if self.features.slots is not None:
            size = self.features.slots[:, 1] - self.features.slots[:, 0]
            if not np.array_equal(size, self.reachable_counts_flat()):
                raise ValueError(
                    "the features' slots do not match the MDPs' reachable rows"
                )
        object.__setattr__(self, "feature_rows", self.features.row_map(start.shape[0]))

    def __getstate__(self) -> dict:
        # the features travel as their own rows (Features.__reduce__), so the
        # row map is made again on arrival
        state = dict(self.__dict__)
        del state["feature_rows"]
        return state

    def __setstate__(self, state: dict) -> None:
        for name, value in state.items():
            object.__setattr__(self, name, value)
        object.__setattr__(
            self, "feature_rows", self.features.row_map(self.start_state.shape[0])
        )

    @property
    def n_mdps(self) -> int:
        """Number of demonstration MDPs (windows are chained per demonstration)."""
        if self.segments is not None:
            return int(self.segments.shape[0] - 1)
        return int(self.start_state.shape[0])

    @property
    def n_windows(self) -> int:
        """Number of window MDPs (``n_mdps`` without ``segments``)."""
        return int(self.start_state.shape[0])

    def flat(self) -> MDPBatch:
        """Every window as an MDP of its own (shares the arrays, no copy)."""
        if self.segments is None:
            return self
        return MDPBatch(
            self.transitions,
            self.features,
            self.start_state,
            self.horizon,
            self.discount,
            self.reach,
        )

    @property
    def n_states(self) -> int:
        return self.transitions.n_states

    @property
    def n_actions(self) -> int:
        return self.transitions.n_actions

    @property
    def n_features(self) -> int:
        return self.features.n_features

    def reachable_counts(self) -> np.ndarray:
        """``[n_mdps]`` number of (t, s) pairs reachable for ``t < H_b``.

        With ``segments``, the sum over each demonstration's windows.
        """
        out = self.reachable_counts_flat()
        if self.segments is not None:
            return np.add.reduceat(out, self.segments[:-1])
        return out

    def slot_rows(self) -> np.ndarray:
        """int64 ``[n_slots]``: the state of every reachable row ``t < H_b``.

        In window order, each window's levels ``t = 0..H_b - 1``: the rows
        features by slot are kept for (:class:`Features`).
        """
        time_ptr, level_ptr, reach = self.reach
        first = time_ptr[:-1]
        lo, hi = level_ptr[first], level_ptr[first + self.horizon]
        return reach[_ranges(lo, hi)]

    def slot_times(self) -> np.ndarray:
        """int64 ``[n_slots]``: the time ``t`` of every row of :meth:`slot_rows`."""
        time_ptr, level_ptr, _ = self.reach
        levels = _ranges(time_ptr[:-1], time_ptr[:-1] + self.horizon)
        t = levels - np.repeat(time_ptr[:-1], self.horizon)
        return np.repeat(t, level_ptr[levels + 1] - level_ptr[levels])

    def by_slot(self) -> MDPBatch:
        """This batch with its indicators kept by slot (reachable rows only).

        The same MDPs and results bit for bit (tested); the indicators take
        the reachable rows' share of their memory.
        """
        feats = self.features
        if feats.slots is not None:
            return self
        counts = self.reachable_counts_flat()
        win = np.repeat(np.arange(self.n_windows), counts)
        ind = feats.indicator
        rows = self.feature_rows[win, 0]
        times = self.slot_times() if ind.shape[1] > 1 else 0
        packed = ind[rows, times, self.slot_rows()][None, None]
        return MDPBatch(
            self.transitions,
            Features(
                packed,
                feats.own_dense(),
                feats.n_indicator,
                feats.names,
                slots=consecutive_slots(counts),
            ),
            self.start_state,
            self.horizon,
            self.discount,
            self.reach,
            segments=self.segments,
        )

    def by_state(self) -> MDPBatch:
        """This batch with its indicators indexed by state (:meth:`by_slot` undone).

        ``[n_windows, max H, S, A, G]``, ``-1`` (no feature) at the rows that
        are not reachable: the same results bit for bit, for small problems.
        """
        feats = self.features
        if feats.slots is None:
            return self
        n_w = self.n_windows
        packed = feats.indicator[0, 0]
        ind = np.full(
            (n_w, int(self.horizon.max()), self.n_states) + packed.shape[1:],
            -1,
            dtype=packed.dtype,
        )
        win = np.repeat(np.arange(n_w), self.reachable_counts_flat())
        ind[win, self.slot_times(), self.slot_rows()] = packed[
            _ranges(feats.slots[:, 0], feats.slots[:, 1])
        ]
        return MDPBatch(
            self.transitions,
            Features(ind, feats.own_dense(), feats.n_indicator, feats.names),
            self.start_state,
            self.horizon,
            self.discount,
            self.reach,
            segments=self.segments,
        )

    def reachable_counts_flat(self) -> np.ndarray:
        """``[n_windows]`` reachable ``(t, s)`` rows ``t < H_b`` of each window."""
        time_ptr, level_ptr, _ = self.reach
        first = time_ptr[:-1]
        return level_ptr[first + self.horizon] - level_ptr[first]

    def dense_features(self, b: int) -> np.ndarray:
        """Dense ``phi[H_b, S, A, K]`` of window ``b`` (small problems only).

        :meth:`Features.to_dense_array` over the window's horizon; with
        features by slot, the rows that are not reachable are 0.
        """
        feats = self.features
        h = int(self.horizon[b])
        if feats.slots is None:
            phi = feats.to_dense_array(b)
            return np.broadcast_to(phi, (max(h, phi.shape[0]),) + phi.shape[1:])[:h]
        time_ptr, level_ptr, reach = self.reach
        phi = np.zeros((h, self.n_states, self.n_actions, feats.n_features))
        levels = level_ptr[time_ptr[b] : time_ptr[b] + h + 1]
        t_of = np.repeat(np.arange(h), np.diff(levels))
        s_of = reach[levels[0] : levels[-1]]
        first = int(feats.slots[b, 0])
        ind = feats.indicator[0, 0, first : first + s_of.size]
        for g in range(ind.shape[2]):
            row, act = np.nonzero(ind[:, :, g] >= 0)
            np.add.at(phi, (t_of[row], s_of[row], act, ind[row, act, g]), 1.0)
        phi[..., feats.n_indicator :] += feats.dense[self.feature_rows[b, 1]][:h]
        return phi

    def subset(self, idx: np.ndarray) -> MDPBatch:
        """The MDPs at ``idx``.

        Their features are a view on this batch's (:meth:`Features.take`: no
        copy), and their reachable levels are copied from this batch's, not
        searched again. Every MDP in order is this batch itself.
        """
        rows, seg = segment_rows(self.segments, idx)
        if _every_row(rows, self.n_windows):
            return self  # immutable: nothing to copy, not even the levels
        return MDPBatch(
            self.transitions,
            self.features.take(rows),
            self.start_state[rows],
            self.horizon[rows],
            self.discount,
            _kernels.subset_levels(*self.reach, np.arange(self.n_windows)[rows]),
            segments=seg,
        )


class RemoteBatch:
    """A batch whose pair computations run elsewhere (:mod:`bcirl.sharded`).

    :func:`bcirl.softvi.evaluate_pairs`,
    :func:`~bcirl.softvi.stored_feature_expectations`,
    :func:`~bcirl.softvi.demo_feature_counts`, the :mod:`bcirl.causal`
    functions and :func:`check_demonstrations` hand such a batch's work to
    its methods of the same names, so that an estimator fits it as it fits
    an :class:`MDPBatch`. What the estimators read of a batch besides
    (``n_mdps``, ``n_features``, ``n_actions``, ``reachable_counts()``,
    ``subset(idx)``) it has as well.
    """


def check_demonstrations(batch: MDPBatch, demos: Demonstrations) -> None:
    """Raise ``ValueError`` unless ``demos`` fit ``batch`` one to one.

    Checks the count, the windows, the start states, the horizons and that
    every observed transition has non-zero probability. A
    :class:`RemoteBatch` checks that ``demos`` are its own.
    """
    if isinstance(batch, RemoteBatch):
        batch.check_demonstrations(demos)
        return
    if demos.n_demos != batch.n_mdps:
        raise ValueError(f"{demos.n_demos} demonstrations for {batch.n_mdps} MDPs")
    if (demos.segments is None) != (batch.segments is None) or (
        demos.segments is not None
        and not np.array_equal(demos.segments, batch.segments)
    ):
        raise ValueError("the demonstrations and the MDPs disagree on the windows")
    batch, demos = batch.flat(), demos.flat()
    if np.any(demos.states[:, 0] != batch.start_state):
        raise ValueError("each demonstration must start at its MDP's start state")
    if np.any(demos.lengths > batch.horizon):
        raise ValueError("a demonstration is longer than its MDP's horizon")
    n = demos.n_demos
    valid = np.arange(demos.actions.shape[1])[None, :] < demos.lengths[:, None]
    i_idx, t_idx = np.nonzero(valid)
    s = demos.states[i_idx, t_idx]
    a = demos.actions[i_idx, t_idx]
    s_next = demos.states[i_idx, t_idx + 1]
    if n and (
        a.max(initial=0) >= batch.n_actions or s.max(initial=0) >= batch.n_states
    ):
        raise ValueError("demonstration state or action index out of range")
    if np.any(s_next >= batch.n_states):
        raise ValueError("demonstration state index out of range")
    succ = batch.transitions.successors[s, a]
    logp = batch.transitions.log_prob[s, a]
    hit = (succ == s_next[:, None]) & np.isfinite(logp)
    bad = ~hit.any(axis=1)
    if np.any(bad):
        j = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"demonstration {int(i_idx[j])} step {int(t_idx[j])}: transition "
            f"{int(s[j])} -a{int(a[j])}-> {int(s_next[j])} has probability 0"
        )
