"""Fits whose demonstrations are split over shards: one batch, computed elsewhere.

The E-step (every demonstration × every candidate reward) and the M-step's
passes are independent across demonstrations (docs/ARCHITECTURE.md, "Sharded
fits"). A :class:`ShardedBatch` is what an estimator fits in place of an
:class:`~bcirl.mdp.MDPBatch`: it holds no MDP, only what the estimators read
of a batch (counts, reachable rows, the demonstrations) and the shard of
every demonstration. Each :class:`ShardWorker` holds one shard's MDPs and
demonstrations where it runs (a Ray actor of :mod:`analysis.parallel`, or
this process: :class:`InProcessShards`), for the whole fit, with the
policies an E-step keeps for the M-step. Each computation sends the rewards
and the pairs of each shard, and gets back per-pair figures (log-likelihoods,
feature expectations, gradient terms, per-demonstration Hessians), which it
puts in the caller's order.

Determinism: a pair's figures are computed by the same kernels on the same
arrays whichever shard computes it and whatever other pairs share the call
(no kernel's figures depend on its schedule: :func:`bcirl.softvi._schedule`),
and every sum over demonstrations is taken here in the caller's order, so a
fit of a :class:`ShardedBatch` is bitwise the fit of the batch it was split
from, for any number of shards (``tests/test_sharded.py``).

The transport is anything with ``n_shards`` and ``call(requests)``
(:class:`ShardCalls`): ``requests`` is a list of ``(shard, method, args)``
run concurrently, one result per request in their order.
"""

from __future__ import annotations

import time
import weakref
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from bcirl import causal, softvi
from bcirl.mdp import Demonstrations, MDPBatch, RemoteBatch, check_demonstrations

#: kept policies a worker holds at most outside a reused buffer (the oldest
#: go first; using them afterwards raises)
MAX_UNBUFFERED = 4


class ShardCalls(Protocol):
    """How a :class:`ShardedBatch` reaches its workers (module docstring)."""

    n_shards: int

    def call(self, requests: Sequence[tuple[int, str, tuple]]) -> list[Any]:
        """Run ``getattr(worker[shard], method)(*args)`` for each request."""
        ...


def plan_shards(batch: MDPBatch, n_shards: int) -> list[np.ndarray]:
    """Demonstrations per shard, balanced by their reachable work.

    Heaviest first to the least-loaded shard (ties: the lower shard), each
    shard's indices sorted. Deterministic; no figure depends on it.

    Args:
        batch: the MDPs (``reachable_counts()`` is each one's work).
        n_shards: ``1 <= n_shards <= batch.n_mdps``.

    Returns:
        ``n_shards`` sorted int64 index arrays that partition the MDPs.
    """
    n = batch.n_mdps
    if not 1 <= n_shards <= max(n, 1):
        raise ValueError(f"need 1 to {n} shards for {n} demonstrations, got {n_shards}")
    work = batch.reachable_counts().astype(np.int64)
    load = np.zeros(n_shards, dtype=np.int64)
    owner = np.zeros(n, dtype=np.int64)
    for b in np.argsort(-work, kind="stable"):
        s = int(np.argmin(load))
        owner[b] = s
        load[s] += work[b]
    return [np.flatnonzero(owner == s) for s in range(n_shards)]


class ShardWorker:
    """One shard's MDPs and demonstrations, and the policies kept on them.

    Every method takes indices local to the shard and returns arrays; the
    :class:`ShardedBatch` that calls it does the bookkeeping.

    Args:
        batch, demos: the shard's MDPs and their demonstrations (checked).
        warm_up: compile (or load) every kernel for them now, so that no
            call of the fit pays for it.
    """

    def __init__(self, batch: MDPBatch, demos: Demonstrations, warm_up: bool = True):
        check_demonstrations(batch, demos)
        self.batch, self.demos = batch, demos
        #: slot -> (generation, policies)
        self._kept: OrderedDict[int, tuple[int, Any]] = OrderedDict()
        self._buffers: dict[int, softvi.PolicyBuffer] = {}
        if warm_up:
            softvi.compile_kernels(batch, demos)
            causal.compile_kernels(batch, demos)

    def _timed(self, fn, *args) -> tuple[Any, int, float]:
        passes, start = softvi.soft_vi_passes(), time.perf_counter()
        out = fn(*args)
        return out, softvi.soft_vi_passes() - passes, time.perf_counter() - start

    def evaluate(
        self,
        thetas: np.ndarray,
        mdp: np.ndarray,
        cluster: np.ndarray,
        with_demos: bool,
        want_features: bool,
        keep: tuple[int, int, bool] | None,
    ) -> tuple:
        """:func:`bcirl.softvi.evaluate_pairs` on local pairs.

        ``keep``: ``(slot, generation, buffered)`` to keep the policies under
        (a buffered slot reuses its memory call after call), or ``None``.

        Returns:
            ``(loglik, log_z, feature_expectation, actual, effective, passes,
            seconds)``.
        """
        buffer = None
        if keep is not None and keep[2]:
            buffer = self._buffers.setdefault(keep[0], softvi.PolicyBuffer())
        ev, passes, seconds = self._timed(
            softvi.evaluate_pairs,
            self.batch,
            thetas,
            mdp,
            cluster,
            self.demos if with_demos else None,
            want_features,
            keep is not None,
            buffer,
        )
        if keep is not None:
            slot, generation, buffered = keep
            self._kept[slot] = (generation, ev.policies)
            self._kept.move_to_end(slot)
            if not buffered:
                unbuffered = [k for k in self._kept if k not in self._buffers]
                for old in unbuffered[:-MAX_UNBUFFERED]:
                    del self._kept[old]
        return (
            ev.loglik,
            ev.log_z,
            ev.feature_expectation,
            ev.actual_updates,
            ev.effective_updates,
            passes,
            seconds,
        )

    def _policies(self, slot: int, generation: int) -> Any:
        kept = self._kept.get(slot)
        if kept is None or kept[0] != generation:
            raise RuntimeError(
                "these kept policies were overwritten or dropped: "
                "evaluate the pairs again"
            )
        return kept[1]

    def stored_features(self, slot: int, generation: int, which: np.ndarray) -> tuple:
        """:func:`bcirl.softvi.stored_feature_expectations`: ``(fe, 0, seconds)``."""
        policies = self._policies(slot, generation)
        return self._timed(
            softvi.stored_feature_expectations, self.batch, policies, which
        )

    def stored_causal(self, slot: int, generation: int, which: np.ndarray) -> tuple:
        """:func:`bcirl.causal.stored_causal_terms`: ``(terms, 0, seconds)``."""
        policies = self._policies(slot, generation)
        return self._timed(
            causal.stored_causal_terms, self.batch, self.demos, policies, which
        )

    def causal_terms(
        self, thetas: np.ndarray, mdp: np.ndarray, cluster: np.ndarray
    ) -> tuple:
        """:func:`bcirl.causal.causal_terms`: ``((loglik, grad), passes, seconds)``."""

        def run() -> tuple[np.ndarray, np.ndarray]:
            ct = causal.causal_terms(self.batch, self.demos, thetas, mdp, cluster)
            return ct.loglik, ct.grad

        return self._timed(run)

    def hessian_terms(self, theta: np.ndarray, mdps: np.ndarray) -> tuple:
        """:func:`bcirl.causal.causal_hessian_terms` of local MDPs ``mdps``."""
        return self._timed(
            causal.causal_hessian_terms,
            self.batch.subset(mdps),
            self.demos.subset(mdps),
            theta,
        )

    def feature_counts(self, mdps: np.ndarray) -> tuple:
        """:func:`bcirl.softvi.demo_feature_counts` of local MDPs ``mdps``."""
        return self._timed(
            softvi.demo_feature_counts,
            self.batch.subset(mdps),
            self.demos.subset(mdps),
        )


class InProcessShards:
    """Workers in this process, called one after the other (for tests and checks).

    Args:
        workers: one :class:`ShardWorker` per shard.
    """

    def __init__(self, workers: Sequence[ShardWorker]):
        self.workers = list(workers)
        self.n_shards = len(self.workers)

    def call(self, requests: Sequence[tuple[int, str, tuple]]) -> list[Any]:
        return [getattr(self.workers[s], name)(*args) for s, name, args in requests]


@dataclass(frozen=True)
class ShardedPolicies:
    """Policies kept on the shards by :meth:`ShardedBatch.evaluate_pairs`.

    Attributes:
        slot, generation: where each shard keeps them.
        pair_shard: ``[n_pairs]`` the shard of each evaluated pair.
        pair_local: ``[n_pairs]`` the pair's place among its shard's pairs.
    """

    slot: int
    generation: int
    pair_shard: np.ndarray
    pair_local: np.ndarray


@dataclass
class ShardStats:
    """What the shards cost, over every view of one :class:`ShardedBatch`.

    Attributes:
        calls: round trips (one per computation, all shards at once).
        seconds: their wall time, in this process.
        busiest_seconds: per round trip, the slowest shard's own compute
            time, summed: ``seconds - busiest_seconds`` is the transport's
            overhead (sending, waiting, gathering).
    """

    calls: int = 0
    seconds: float = 0.0
    busiest_seconds: float = 0.0

    @property
    def overhead_seconds(self) -> float:
        return max(self.seconds - self.busiest_seconds, 0.0)


@dataclass
class _Shared:
    """What every view of one sharded batch shares."""

    shards: ShardCalls
    shard_of: np.ndarray
    local_of: np.ndarray
    reachable: np.ndarray
    demos: Demonstrations
    n_states: int
    n_actions: int
    n_features: int
    stats: ShardStats = field(default_factory=ShardStats)
    slots: int = 0
    generations: dict[int, int] = field(default_factory=dict)
    buffer_slots: weakref.WeakKeyDictionary = field(
        default_factory=weakref.WeakKeyDictionary
    )


class ShardedBatch(RemoteBatch):
    """A batch split over shards, fitted as the batch it was split from.

    Build it with :meth:`from_shards`; ``subset(idx)`` gives views on the
    same shards.
    """

    def __init__(self, shared: _Shared, members: np.ndarray):
        self._shared = shared
        self.members = np.ascontiguousarray(members, dtype=np.int64)
        self._demos: Demonstrations | None = None

    @classmethod
    def from_shards(
        cls,
        shards: ShardCalls,
        plan: Sequence[np.ndarray],
        batch: MDPBatch,
        demos: Demonstrations,
    ) -> ShardedBatch:
        """The batch ``batch`` (with ``demos``) whose shard ``s`` holds ``plan[s]``.

        Args:
            shards: the workers, worker ``s`` built on
                ``batch.subset(plan[s])`` and ``demos.subset(plan[s])``.
            plan: a partition of the MDPs (:func:`plan_shards`).
            batch, demos: the whole data (read here, not kept).
        """
        check_demonstrations(batch, demos)
        n = batch.n_mdps
        if shards.n_shards != len(plan):
            raise ValueError("one worker per shard of the plan is needed")
        shard_of = np.full(n, -1, dtype=np.int64)
        local_of = np.full(n, -1, dtype=np.int64)
        for s, idx in enumerate(plan):
            idx = np.asarray(idx, dtype=np.int64)
            if np.any(shard_of[idx] >= 0):
                raise ValueError("the shards' demonstrations overlap")
            shard_of[idx] = s
            local_of[idx] = np.arange(idx.size)
        if np.any(shard_of < 0):
            raise ValueError("every demonstration needs a shard")
        shared = _Shared(
            shards,
            shard_of,
            local_of,
            batch.reachable_counts().copy(),
            demos,
            batch.n_states,
            batch.n_actions,
            batch.n_features,
        )
        return cls(shared, np.arange(n))

    # ---------------------------------------------- what estimators read
    @property
    def n_mdps(self) -> int:
        return int(self.members.shape[0])

    @property
    def n_states(self) -> int:
        return self._shared.n_states

    @property
    def n_actions(self) -> int:
        return self._shared.n_actions

    @property
    def n_features(self) -> int:
        return self._shared.n_features

    @property
    def n_shards(self) -> int:
        """The shards the demonstrations are split over."""
        return int(self._shared.shards.n_shards)

    @property
    def stats(self) -> ShardStats:
        """The shards' cost so far (:class:`ShardStats`), shared by every view."""
        return self._shared.stats

    def reachable_counts(self) -> np.ndarray:
        return self._shared.reachable[self.members]

    def subset(self, idx: np.ndarray) -> ShardedBatch:
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= self.n_mdps):
            raise ValueError("subset index outside [0, n_mdps)")
        return ShardedBatch(self._shared, self.members[idx])

    # ---------------------------------------------- bookkeeping
    def own_demonstrations(self) -> Demonstrations:
        """This view's demonstrations, as ``demos.subset`` gives them."""
        if self._demos is None:
            self._demos = self._shared.demos.subset(self.members)
        return self._demos

    def check_demonstrations(self, demos: Demonstrations) -> None:
        """Raise ``ValueError`` unless ``demos`` are this view's own."""
        own = self.own_demonstrations()
        if demos is own:
            return
        same = demos.n_demos == own.n_demos and all(
            np.array_equal(getattr(demos, name), getattr(own, name))
            for name in ("states", "actions", "lengths")
        )
        if not same or (demos.segments is None) != (own.segments is None):
            raise ValueError(
                "a sharded batch is fitted only with its own demonstrations"
            )
        if own.segments is not None and not np.array_equal(
            demos.segments, own.segments
        ):
            raise ValueError(
                "a sharded batch is fitted only with its own demonstrations"
            )

    def _groups(self, view_mdp: np.ndarray) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """``(shard, positions, local MDPs)`` of the items at view MDPs ``view_mdp``."""
        g = self.members[view_mdp]
        shard = self._shared.shard_of[g]
        local = self._shared.local_of[g]
        return [
            (int(s), pos, local[pos])
            for s in np.unique(shard)
            for pos in (np.flatnonzero(shard == s),)
        ]

    def _run(self, requests: list[tuple[int, str, tuple]]) -> list[Any]:
        """One round trip; ``(out, passes, seconds)`` results, counted."""
        stats = self._shared.stats
        start = time.perf_counter()
        results = self._shared.shards.call(requests) if requests else []
        stats.calls += 1
        stats.seconds += time.perf_counter() - start
        stats.busiest_seconds += max((r[-1] for r in results), default=0.0)
        softvi.count_passes(sum(int(r[-2]) for r in results))
        return results

    def _keep_slot(self, policy_buffer: Any) -> tuple[int, int, bool]:
        shared = self._shared
        slot = None
        if policy_buffer is not None:
            slot = shared.buffer_slots.get(policy_buffer)
        if slot is None:
            slot = shared.slots
            shared.slots += 1
            if policy_buffer is not None:
                shared.buffer_slots[policy_buffer] = slot
        generation = shared.generations.get(slot, -1) + 1
        shared.generations[slot] = generation
        return slot, generation, policy_buffer is not None

    # ---------------------------------------------- the computations
    def evaluate_pairs(
        self,
        thetas: np.ndarray,
        pair_mdp: np.ndarray | None,
        pair_cluster: np.ndarray | None,
        demos: Demonstrations | None,
        want_features: bool,
        keep_policies: bool,
        policy_buffer: Any,
    ) -> softvi.PairEvaluation:
        """:func:`bcirl.softvi.evaluate_pairs` (same arguments and results)."""
        thetas = softvi._check_thetas(self, thetas)  # type: ignore[arg-type]
        pair_mdp, pair_cluster = softvi.check_pairs(
            self, thetas, pair_mdp, pair_cluster
        )
        if demos is not None:
            self.check_demonstrations(demos)
        keep = self._keep_slot(policy_buffer) if keep_policies else None
        groups = self._groups(pair_mdp)
        requests = [
            (
                s,
                "evaluate",
                (
                    thetas,
                    local,
                    pair_cluster[pos],
                    demos is not None,
                    want_features,
                    keep,
                ),
            )
            for s, pos, local in groups
        ]
        n_pairs = pair_mdp.shape[0]
        loglik, log_z = np.zeros(n_pairs), np.zeros(n_pairs)
        fe = np.zeros((n_pairs, self.n_features)) if want_features else None
        pair_shard = np.zeros(n_pairs, dtype=np.int64)
        pair_local = np.zeros(n_pairs, dtype=np.int64)
        actual = effective = 0
        for (s, pos, _), result in zip(groups, self._run(requests), strict=True):
            ll, lz, f, act, eff = result[:5]
            loglik[pos], log_z[pos] = ll, lz
            if fe is not None:
                fe[pos] = f
            pair_shard[pos] = s
            pair_local[pos] = np.arange(pos.size)
            actual, effective = actual + int(act), effective + int(eff)
        stored = None
        if keep is not None:
            stored = ShardedPolicies(keep[0], keep[1], pair_shard, pair_local)
        return softvi.PairEvaluation(loglik, log_z, fe, actual, effective, stored)

    def _stored(
        self, stored: ShardedPolicies, which: np.ndarray, method: str
    ) -> np.ndarray:
        which = np.ascontiguousarray(which, dtype=np.int64).reshape(-1)
        if not isinstance(stored, ShardedPolicies):
            raise TypeError("a sharded batch's policies are ShardedPolicies")
        n_pairs = stored.pair_shard.shape[0]
        if which.size and (which.min() < 0 or which.max() >= n_pairs):
            raise ValueError("stored pair index out of range")
        out = np.zeros((which.size, self.n_features))
        shard = stored.pair_shard[which]
        groups = [(int(s), np.flatnonzero(shard == s)) for s in np.unique(shard)]
        requests = [
            (s, method, (stored.slot, stored.generation, stored.pair_local[which[pos]]))
            for s, pos in groups
        ]
        for (_, pos), result in zip(groups, self._run(requests), strict=True):
            out[pos] = result[0]
        return out

    def stored_feature_expectations(
        self, stored: ShardedPolicies, which: np.ndarray
    ) -> np.ndarray:
        """:func:`bcirl.softvi.stored_feature_expectations`."""
        return self._stored(stored, which, "stored_features")

    def stored_causal_terms(
        self, demos: Demonstrations, stored: ShardedPolicies, which: np.ndarray
    ) -> np.ndarray:
        """:func:`bcirl.causal.stored_causal_terms`."""
        self.check_demonstrations(demos)
        return self._stored(stored, which, "stored_causal")

    def causal_terms(
        self,
        demos: Demonstrations,
        thetas: np.ndarray,
        pair_mdp: np.ndarray | None,
        pair_cluster: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """:func:`bcirl.causal.causal_terms`: ``(loglik, grad)``."""
        self.check_demonstrations(demos)
        thetas = softvi._check_thetas(self, thetas)  # type: ignore[arg-type]
        pair_mdp, pair_cluster = softvi.check_pairs(
            self, thetas, pair_mdp, pair_cluster
        )
        groups = self._groups(pair_mdp)
        requests = [
            (s, "causal_terms", (thetas, local, pair_cluster[pos]))
            for s, pos, local in groups
        ]
        loglik = np.zeros(pair_mdp.size)
        grad = np.zeros((pair_mdp.size, self.n_features))
        for (_, pos, _), result in zip(groups, self._run(requests), strict=True):
            loglik[pos], grad[pos] = result[0]
        return loglik, grad

    def _per_demo(self, method: str, *args: Any) -> list[tuple[np.ndarray, Any]]:
        groups = self._groups(np.arange(self.n_mdps))
        requests = [(s, method, (*args, local)) for s, _, local in groups]
        return [
            (pos, result[0])
            for (_, pos, _), result in zip(groups, self._run(requests), strict=True)
        ]

    def causal_hessian_terms(
        self, demos: Demonstrations, theta: np.ndarray
    ) -> np.ndarray:
        """:func:`bcirl.causal.causal_hessian_terms`."""
        self.check_demonstrations(demos)
        d = self.n_features
        out = np.zeros((self.n_mdps, d, d))
        for pos, terms in self._per_demo("hessian_terms", theta):
            out[pos] = terms
        return out

    def demo_feature_counts(self, demos: Demonstrations) -> np.ndarray:
        """:func:`bcirl.softvi.demo_feature_counts`."""
        self.check_demonstrations(demos)
        out = np.zeros((self.n_mdps, self.n_features))
        for pos, counts in self._per_demo("feature_counts"):
            out[pos] = counts
        return out


def in_process(batch: MDPBatch, demos: Demonstrations, n_shards: int) -> ShardedBatch:
    """``batch`` split into ``n_shards`` shards run in this process (for checks)."""
    plan = plan_shards(batch, n_shards)
    workers = [ShardWorker(batch.subset(idx), demos.subset(idx)) for idx in plan]
    return ShardedBatch.from_shards(InProcessShards(workers), plan, batch, demos)
