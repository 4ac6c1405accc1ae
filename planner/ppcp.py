"""PPCP (Likhachev & Stentz) for landing-site selection, with k memory slots.

Projected belief states are (location, bad set, memory): the bad set is a
bitmask of sites known bad, memory the ordered tuple of the last k sites
sensed good (most recent first, coded as an integer), location 0 for the base
and s + 1 for "over site s, sensed". Every other site is unknown in the
projection: a site sensed good and dropped from memory is forgotten.

v-values live in rows keyed by the bad set (an open-addressing hash table of
bitmasks), one row holding every (location, memory) pair, because a PPCP
search from a pivot keeps the bad set fixed and moves only location and
memory. Each search is a backward Dijkstra from the goal over that slice:
sensing site s from (O_s, mem) has the preferred (good) outcome inside the
slice, (S_s, push(mem, s)), and the bad outcome (S_s, bad + s, mem) outside,
valued by its current v. Values start at an admissible bound and only grow.

The main loop: search from the pivot, copy the path's g-values into v along
the preferred outcomes (UpdateMDP), then walk the current policy from the
start and pick the deepest state that is unexplored or whose best action's
one-step backup exceeds its v (the "search from the parent of the
inconsistent hover state" rule). No such state: converged.
"""
from __future__ import annotations

import itertools
import time

import numpy as np
from numba import njit

from planner.plan import Plan
from planner.policy import BAD, GOOD, UNKNOWN, FlyTo, Land, Node, ReturnToBase, expected_cost, tree_size
from planner.problem import LandingProblem, ProblemError

ACT_NONE = -1  # not yet explored
ACT_RETURN = -2
ACT_LAND0 = -3  # land at site i is encoded ACT_LAND0 - i

HEURISTIC_DETERMINISTIC = 0  # cheapest completion assuming every unknown site good (the paper's example)
HEURISTIC_PANDORA = 1  # one exact step + Weitzman's index-rule bound of a relaxed problem

STATUS_CONVERGED, STATUS_BUDGET, STATUS_GROW = 0, 1, 2

# stats array slots
_S_SEARCHES, _S_EXPANSIONS, _S_ROWS, _S_KEYS, _S_WALK, _S_PLOC, _S_PBAD, _S_PMEM, _S_LOGGED = range(9)
_N_STATS = 9

MAX_SITES = 62
_MAX_ROW_WIDTH = 200_000
_INF = np.inf


# ------------------------------------------------------------------ hash table of bad sets
@njit(cache=True)
def _slot(keys, key):
    mask = keys.size - 1
    h = (np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(23)
    i = np.int64(h & np.uint64(mask))
    while True:
        stored = keys[i]
        if stored == key or stored == -1:
            return i
        i = (i + 1) & mask


@njit(cache=True)
def _rehash(keys, vals, new_size):
    new_keys = np.full(new_size, -1, np.int64)
    new_vals = np.full(new_size, -1, np.int64)
    for i in range(keys.size):
        if keys[i] != -1:
            j = _slot(new_keys, keys[i])
            new_keys[j] = keys[i]
            new_vals[j] = vals[i]
    return new_keys, new_vals


# ------------------------------------------------------------------ admissible initial values
@njit(cache=True)
def _init_row(row, bad, n, k, heuristic, p, sense, finish, qs, r2b, fly, order, relax_cost,
              mem_mask, mem_sites, V, A, stamp):
    """Fill row `row` (bad set `bad`) with admissible values; terminal states get their exact value."""
    M = mem_mask.size
    full = (np.int64(1) << n) - 1
    inf = np.inf
    if bad == full:
        for loc in range(n + 1):
            for c in range(M):
                idx = loc * M + c
                stamp[row, idx] = 0
                if loc > 0 and c == 0:
                    V[row, idx] = r2b[loc - 1]
                    A[row, idx] = ACT_RETURN
                else:
                    V[row, idx] = inf
                    A[row, idx] = ACT_NONE
        return
    # Relaxed problem: the flight into site s costs at least its cheapest incoming leg, any
    # known-good site can be taken at its finish cost, the return costs at least the cheapest
    # return. Its optimum is Weitzman's order by finish + relax_cost / p, landing at the first good.
    # tail[i] = value of the index policy over the unknown sites from position i on;
    # without[s] = the same over the unknown sites minus s.
    # Later legs start at a site still unknown now, so the cheapest incoming leg is taken over those.
    unknown = np.empty(n, np.int64)
    m = 0
    for s in range(n):
        if not (bad >> s) & 1:
            unknown[m] = s
            m += 1
    r_min = np.inf
    index = np.empty(m)
    rc = np.empty(n)
    for i in range(m):
        s = unknown[i]
        r_min = min(r_min, r2b[s])
        leg = np.inf
        for j in range(m):
            a = unknown[j]
            if a != s and fly[a + 1, s + 1] < leg:
                leg = fly[a + 1, s + 1]
        if leg == np.inf:
            leg = 0.0
        rc[s] = leg + sense[s]
        index[i] = finish[s] + rc[s] / p[s] if p[s] > 0.0 else np.inf
    seq = unknown[:m][np.argsort(index, kind="mergesort")]
    relax_cost = rc
    tail = np.empty(m + 1)
    tail[m] = r_min
    for i in range(m - 1, -1, -1):
        s = seq[i]
        tail[i] = relax_cost[s] + p[s] * finish[s] + (1.0 - p[s]) * tail[i + 1]
    without = np.empty(n)
    head = 0.0
    survive = 1.0
    for i in range(m):
        s = seq[i]
        without[s] = head + survive * tail[i + 1]
        head += survive * (relax_cost[s] + p[s] * finish[s])
        survive *= 1.0 - p[s]
    bound_all = tail[0]
    for loc in range(n + 1):
        here = loc - 1
        h0 = inf
        if here >= 0 and not (bad >> here) & 1:
            h0 = finish[here]
        for i in range(m):
            s = seq[i]
            if s == here:
                continue
            if heuristic == HEURISTIC_DETERMINISTIC:
                cand = fly[loc, s + 1] + sense[s] + finish[s]
            else:
                cand = fly[loc, s + 1] + sense[s] + p[s] * min(finish[s], bound_all) + (1.0 - p[s]) * without[s]
            if cand < h0:
                h0 = cand
        for c in range(M):
            idx = loc * M + c
            stamp[row, idx] = 0
            A[row, idx] = ACT_NONE
            if mem_mask[c] & bad or (loc == 0 and (c != 0 or bad != 0)):
                V[row, idx] = inf
                continue
            best = h0
            best_land = ACT_NONE
            if here >= 0 and not (bad >> here) & 1 and (k == 0 or (mem_sites[c, 0] == here)):
                best = finish[here]
                best_land = ACT_LAND0 - here
            for t in range(k):
                r = mem_sites[c, t]
                if r < 0:
                    break
                if r != here:
                    cand = fly[loc, r + 1] + qs[r] + finish[r]
                    if cand < best:
                        best = cand
                        best_land = ACT_LAND0 - r
            # With no unknown site left to fly to, the best landing is the exact value.
            targets = 0
            for i in range(m):
                s = seq[i]
                if s != here and not (mem_mask[c] >> s) & 1:
                    targets += 1
            if targets == 0:
                A[row, idx] = best_land
            V[row, idx] = min(best, h0) if targets > 0 else best


@njit(cache=True)
def _get_row(bad, keys, vals, stats, n, k, heuristic, p, sense, finish, qs, r2b, fly, order, relax_cost,
             mem_mask, mem_sites, V, A, stamp):
    i = _slot(keys, bad)
    if keys[i] == bad:
        return vals[i]
    row = stats[_S_ROWS]
    keys[i] = bad
    vals[i] = row
    stats[_S_ROWS] += 1
    stats[_S_KEYS] += 1
    _init_row(row, bad, n, k, heuristic, p, sense, finish, qs, r2b, fly, order, relax_cost,
              mem_mask, mem_sites, V, A, stamp)
    return row


# ------------------------------------------------------------------ binary heap (lazy deletion)
@njit(cache=True)
def _heap_push(hk, hv, size, key, val):
    i = size
    hk[i] = key
    hv[i] = val
    while i > 0:
        parent = (i - 1) >> 1
        if hk[parent] <= hk[i]:
            break
        hk[parent], hk[i] = hk[i], hk[parent]
        hv[parent], hv[i] = hv[i], hv[parent]
        i = parent
    return size + 1


@njit(cache=True)
def _heap_pop(hk, hv, size):
    key = hk[0]
    val = hv[0]
    size -= 1
    hk[0] = hk[size]
    hv[0] = hv[size]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        child = left
        if left + 1 < size and hk[left + 1] < hk[left]:
            child = left + 1
        if hk[i] <= hk[child]:
            break
        hk[child], hk[i] = hk[i], hk[child]
        hv[child], hv[i] = hv[i], hv[child]
        i = child
    return key, val, size


# ------------------------------------------------------------------ one PPCP iteration
@njit(cache=True)
def _compute_path_and_update(ploc, pbad, pmem, n, k, heuristic, p, sense, finish, qs, r2b, fly, order,
                             relax_cost, mem_mask, mem_sites, push, pre_ptr, pre_idx,
                             keys, vals, V, A, stamp, stats, gS, gO, bestS, closedS, closedO, hk, hv):
    """ComputePath(pivot) then UpdateMDP(pivot). Returns the pivot's new value."""
    M = mem_mask.size
    W = (n + 1) * M
    full = (np.int64(1) << n) - 1
    inf = np.inf
    sid = stats[_S_SEARCHES] + 1
    stats[_S_SEARCHES] = sid
    row = _get_row(pbad, keys, vals, stats, n, k, heuristic, p, sense, finish, qs, r2b, fly, order,
                   relax_cost, mem_mask, mem_sites, V, A, stamp)
    size = 0
    # Terminal edges into the goal: land here, land at a remembered site, or return when all bad.
    for loc in range(n + 1):
        here = loc - 1
        here_good = here >= 0 and not (pbad >> here) & 1
        for c in range(M):
            idx = loc * M + c
            gS[idx] = inf
            bestS[idx] = ACT_NONE
            if mem_mask[c] & pbad or (loc == 0 and (c != 0 or pbad != 0)):
                continue
            if k > 0 and here_good and mem_sites[c, 0] != here:
                continue
            g = inf
            a = ACT_NONE
            if here_good:
                g = finish[here]
                a = ACT_LAND0 - here
            for t in range(k):
                r = mem_sites[c, t]
                if r < 0:
                    break
                if r != here:
                    cand = fly[loc, r + 1] + qs[r] + finish[r]
                    if cand < g:
                        g = cand
                        a = ACT_LAND0 - r
            if pbad == full and here >= 0 and c == 0:
                g = r2b[here]
                a = ACT_RETURN
            if g < inf:
                gS[idx] = g
                bestS[idx] = a
                size = _heap_push(hk, hv, size, g, idx)
    for i in range(n * M):
        gO[i] = inf
    target = ploc * M + pmem
    expansions = 0
    while size > 0:
        g, node, size = _heap_pop(hk, hv, size)
        if node < W:
            if closedS[node] == sid or g > gS[node]:
                continue
            closedS[node] = sid
            expansions += 1
            if node == target:
                break
            loc = node // M
            c = node - loc * M
            s = loc - 1
            if s < 0 or (pbad >> s) & 1:
                continue
            if k > 0 and mem_sites[c, 0] != s:
                continue
            # (S_s, c) is the preferred outcome of sensing s from (O_s, c0) for every c0 with push(c0, s) = c.
            brow = _get_row(pbad | (np.int64(1) << s), keys, vals, stats, n, k, heuristic, p, sense, finish, qs,
                            r2b, fly, order, relax_cost, mem_mask, mem_sites, V, A, stamp)
            key = c * n + s
            for e in range(pre_ptr[key], pre_ptr[key + 1]):
                c0 = pre_idx[e]
                if mem_mask[c0] & pbad:
                    continue
                v_bad = V[brow, (s + 1) * M + c0]
                go = sense[s] + p[s] * g + (1.0 - p[s]) * max(v_bad, g)
                oi = s * M + c0
                if go < gO[oi]:
                    gO[oi] = go
                    size = _heap_push(hk, hv, size, go, W + oi)
        else:
            oi = node - W
            if closedO[oi] == sid or g > gO[oi]:
                continue
            closedO[oi] = sid
            expansions += 1
            s = oi // M
            c0 = oi - s * M
            for loc in range(n + 1):
                if loc == s + 1 or (loc == 0 and (pbad != 0 or c0 != 0)):
                    continue
                here = loc - 1
                if k > 0 and here >= 0 and not (pbad >> here) & 1 and mem_sites[c0, 0] != here:
                    continue
                idx = loc * M + c0
                if closedS[idx] == sid:
                    continue
                cand = fly[loc, s + 1] + g
                if cand < gS[idx]:
                    gS[idx] = cand
                    bestS[idx] = s
                    size = _heap_push(hk, hv, size, cand, idx)
    stats[_S_EXPANSIONS] += expansions
    # UpdateMDP: follow the found path along preferred outcomes.
    node = target
    while True:
        V[row, node] = gS[node]
        a = bestS[node]
        A[row, node] = a
        if a < 0:
            break
        c = node % M
        node = (a + 1) * M + push[c, a]
    return gS[target]


@njit(cache=True)
def _find_pivot(n, k, heuristic, p, sense, finish, qs, r2b, fly, order, relax_cost, mem_mask, mem_sites, push,
                keys, vals, V, A, stamp, stats, st_bad, st_loc, st_mem, st_depth, tol):
    """Deepest state on the current policy that is unexplored or inconsistent; -1 in loc if none.

    Returns (loc, bad, mem, overflow). The policy is walked from the start over both
    outcomes of each sensing action, each projected state once.
    """
    M = mem_mask.size
    walk = stats[_S_WALK] + 1
    stats[_S_WALK] = walk
    cap = st_bad.size
    top = 0
    st_bad[0] = 0
    st_loc[0] = 0
    st_mem[0] = 0
    st_depth[0] = 0
    top = 1
    best_depth = -1
    b_loc, b_bad, b_mem = -1, np.int64(0), 0
    while top > 0:
        top -= 1
        bad = st_bad[top]
        loc = st_loc[top]
        c = st_mem[top]
        d = st_depth[top]
        if stats[_S_ROWS] + 2 > V.shape[0] or 2 * (stats[_S_KEYS] + 2) > keys.size:
            return -1, np.int64(0), 0, True
        row = _get_row(bad, keys, vals, stats, n, k, heuristic, p, sense, finish, qs, r2b, fly, order,
                       relax_cost, mem_mask, mem_sites, V, A, stamp)
        idx = loc * M + c
        if stamp[row, idx] == walk:
            continue
        stamp[row, idx] = walk
        a = A[row, idx]
        if a == ACT_NONE:
            if d > best_depth:
                best_depth, b_loc, b_bad, b_mem = d, loc, bad, c
            continue
        if a < 0:
            continue
        s = a
        gc = push[c, s]
        sbad = bad | (np.int64(1) << s)
        brow = _get_row(sbad, keys, vals, stats, n, k, heuristic, p, sense, finish, qs, r2b, fly, order,
                        relax_cost, mem_mask, mem_sites, V, A, stamp)
        q = fly[loc, s + 1] + sense[s] + p[s] * V[row, (s + 1) * M + gc] + (1.0 - p[s]) * V[brow, (s + 1) * M + c]
        if q > V[row, idx] + tol * max(1.0, abs(q)) and d > best_depth:
            best_depth, b_loc, b_bad, b_mem = d, loc, bad, c
        if top + 2 > cap:
            return -1, np.int64(0), 0, True
        st_bad[top], st_loc[top], st_mem[top], st_depth[top] = sbad, s + 1, c, d + 1
        top += 1
        st_bad[top], st_loc[top], st_mem[top], st_depth[top] = bad, s + 1, gc, d + 1
        top += 1
    return b_loc, b_bad, b_mem, False


@njit(cache=True)
def _run(budget, n, k, heuristic, p, sense, finish, qs, r2b, fly, order, relax_cost, mem_mask, mem_sites, push,
         pre_ptr, pre_idx, keys, vals, V, A, stamp, stats, gS, gO, bestS, closedS, closedO, hk, hv,
         st_bad, st_loc, st_mem, st_depth, tol, log):
    """Run up to `budget` PPCP iterations from the stored pivot. Returns a STATUS_* code."""
    for _ in range(budget):
        if stats[_S_ROWS] + n + 2 > V.shape[0] or 2 * (stats[_S_KEYS] + n + 2) > keys.size:
            return STATUS_GROW
        ploc, pbad, pmem = stats[_S_PLOC], stats[_S_PBAD], stats[_S_PMEM]
        if stats[_S_LOGGED] < log.shape[0]:
            log[stats[_S_LOGGED], 0] = ploc
            log[stats[_S_LOGGED], 1] = pbad
            log[stats[_S_LOGGED], 2] = pmem
            stats[_S_LOGGED] += 1
        _compute_path_and_update(ploc, pbad, pmem, n, k, heuristic, p, sense, finish, qs, r2b, fly, order,
                                 relax_cost, mem_mask, mem_sites, push, pre_ptr, pre_idx, keys, vals, V, A,
                                 stamp, stats, gS, gO, bestS, closedS, closedO, hk, hv)
        if stats[_S_ROWS] + 2 * n + 2 > V.shape[0] or 2 * (stats[_S_KEYS] + 2 * n + 2) > keys.size:
            # Walking the policy may touch rows; make room first, then walk on the next call.
            stats[_S_PLOC] = -2
            return STATUS_GROW
        loc, bad, mem, overflow = _find_pivot(n, k, heuristic, p, sense, finish, qs, r2b, fly, order, relax_cost,
                                              mem_mask, mem_sites, push, keys, vals, V, A, stamp, stats,
                                              st_bad, st_loc, st_mem, st_depth, tol)
        if overflow:
            stats[_S_PLOC] = -2
            return STATUS_GROW
        if loc < 0:
            stats[_S_PLOC] = -1
            return STATUS_CONVERGED
        stats[_S_PLOC], stats[_S_PBAD], stats[_S_PMEM] = loc, bad, mem
    return STATUS_BUDGET


@njit(cache=True)
def _resume_pivot(n, k, heuristic, p, sense, finish, qs, r2b, fly, order, relax_cost, mem_mask, mem_sites, push,
                  keys, vals, V, A, stamp, stats, st_bad, st_loc, st_mem, st_depth, tol):
    loc, bad, mem, overflow = _find_pivot(n, k, heuristic, p, sense, finish, qs, r2b, fly, order, relax_cost,
                                          mem_mask, mem_sites, push, keys, vals, V, A, stamp, stats,
                                          st_bad, st_loc, st_mem, st_depth, tol)
    if overflow:
        return STATUS_GROW
    if loc < 0:
        stats[_S_PLOC] = -1
        return STATUS_CONVERGED
    stats[_S_PLOC], stats[_S_PBAD], stats[_S_PMEM] = loc, bad, mem
    return STATUS_BUDGET


@njit(cache=True)
def _lookup(keys, vals, bad):
    i = _slot(keys, bad)
    return vals[i] if keys[i] == bad else -1


# ------------------------------------------------------------------ memory codes
def _memory_tables(n: int, k: int):
    """Codes for ordered tuples of up to k distinct sites (most recent first); code 0 is empty."""
    codes: list[tuple[int, ...]] = [()]
    for length in range(1, k + 1):
        codes.extend(itertools.permutations(range(n), length))
    index = {t: i for i, t in enumerate(codes)}
    M = len(codes)
    push = np.full((M, n), -1, np.int64)
    for i, t in enumerate(codes):
        for s in range(n):
            if s not in t:
                push[i, s] = index[((s,) + t)[:k]] if k > 0 else 0
    mem_mask = np.array([sum(1 << s for s in t) for t in codes], np.int64)
    mem_sites = np.full((M, max(k, 1)), -1, np.int64)
    for i, t in enumerate(codes):
        mem_sites[i, : len(t)] = t
    # Pre-images of push: for each (code, site), the codes c0 with push[c0, site] == code.
    buckets: list[list[int]] = [[] for _ in range(M * n)]
    for c0 in range(M):
        for s in range(n):
            if push[c0, s] >= 0:
                buckets[push[c0, s] * n + s].append(c0)
    pre_ptr = np.zeros(M * n + 1, np.int64)
    pre_ptr[1:] = np.cumsum([len(b) for b in buckets])
    pre_idx = np.array([c for b in buckets for c in b], np.int64)
    return codes, index, push, mem_mask, mem_sites, pre_ptr, pre_idx


class PPCPSolver:
    """PPCP state for one problem; `solve()` runs to convergence or the time limit."""

    def __init__(self, problem: LandingProblem, memory_slots: int = 0, heuristic: str = "pandora",
                 log_pivots: int = 0):
        n, k = problem.n_sites, int(memory_slots)
        if n > MAX_SITES:
            raise ProblemError(f"sites: PPCP handles at most {MAX_SITES} sites, got {n}")
        if k < 0:
            raise ProblemError(f"memory_slots: must be >= 0, got {k}")
        k = min(k, n)
        if heuristic not in ("pandora", "deterministic"):
            raise ValueError(f"heuristic must be 'pandora' or 'deterministic', got {heuristic!r}")
        self.problem, self.n, self.k = problem, n, k
        self.codes, self.code_index, push, mem_mask, mem_sites, pre_ptr, pre_idx = _memory_tables(n, k)
        M = len(self.codes)
        self.M = M
        W = (n + 1) * M
        if W > _MAX_ROW_WIDTH:
            raise ProblemError(f"memory_slots: {k} slots over {n} sites make {W} states per bad set; too many")
        fly = np.ascontiguousarray(problem.fly_cost, dtype=np.float64)
        sense = np.ascontiguousarray(problem.sense_cost, dtype=np.float64)
        p = np.ascontiguousarray(problem.p_good, dtype=np.float64)
        finish = np.ascontiguousarray(problem.finish_cost, dtype=np.float64)
        incoming = np.where(np.eye(n + 1, dtype=bool), np.inf, fly).min(axis=0)[1:]
        relax_cost = incoming + sense
        with np.errstate(divide="ignore"):
            index = np.where(p > 0, finish + relax_cost / np.maximum(p, 1e-300), np.inf)
        order = np.argsort(index, kind="stable").astype(np.int64)
        self._problem_args = (
            n, k, HEURISTIC_PANDORA if heuristic == "pandora" else HEURISTIC_DETERMINISTIC, p, sense, finish,
            np.ascontiguousarray(problem.quicksense_cost, dtype=np.float64),
            np.ascontiguousarray(problem.return2base_cost, dtype=np.float64), fly, order, relax_cost,
            mem_mask, mem_sites,
        )
        self.push, self.pre_ptr, self.pre_idx = push, pre_ptr, pre_idx
        rows = 64
        self.keys = np.full(256, -1, np.int64)
        self.vals = np.full(256, -1, np.int64)
        self.V = np.empty((rows, W))
        self.A = np.empty((rows, W), np.int32)
        self.stamp = np.zeros((rows, W), np.int64)
        self.stats = np.zeros(_N_STATS, np.int64)
        self.gS = np.empty(W)
        self.gO = np.empty(n * M)
        self.bestS = np.empty(W, np.int32)
        self.closedS = np.zeros(W, np.int64)
        self.closedO = np.zeros(n * M, np.int64)
        heap_cap = W + n * M * (n + 2) + 16
        self.hk = np.empty(heap_cap)
        self.hv = np.empty(heap_cap, np.int64)
        self._stack(1024)
        self.log = np.zeros((log_pivots, 3), np.int64)
        self.tol = 1e-9
        self.status = STATUS_BUDGET
        self._grow()  # creates the start row

    def _stack(self, cap: int) -> None:
        self.st_bad = np.empty(cap, np.int64)
        self.st_loc = np.empty(cap, np.int64)
        self.st_mem = np.empty(cap, np.int64)
        self.st_depth = np.empty(cap, np.int64)

    def _grow(self) -> None:
        n = self.n
        need_rows = int(self.stats[_S_ROWS]) + 4 * n + 8
        if need_rows > self.V.shape[0]:
            rows = max(need_rows, 2 * self.V.shape[0])
            W = self.V.shape[1]
            for name, dtype in (("V", np.float64), ("A", np.int32), ("stamp", np.int64)):
                old = getattr(self, name)
                new = np.zeros((rows, W), dtype)
                new[: old.shape[0]] = old
                setattr(self, name, new)
        need_keys = 2 * (int(self.stats[_S_KEYS]) + 4 * n + 8)
        if need_keys > self.keys.size:
            size = self.keys.size
            while size < 2 * need_keys:
                size *= 2
            self.keys, self.vals = _rehash(self.keys, self.vals, size)
        if self.stats[_S_ROWS] == 0:
            self._row(0)

    def _row(self, bad: int) -> int:
        return int(_get_row(np.int64(bad), self.keys, self.vals, self.stats, *self._problem_args, self.V, self.A,
                            self.stamp))

    def _search(self, loc: int, bad: int, mem: int) -> None:
        """One ComputePath + UpdateMDP from a given projected state (used to complete a partial policy)."""
        self._grow()
        _compute_path_and_update(loc, np.int64(bad), mem, *self._problem_args, self.push, self.pre_ptr, self.pre_idx,
                                 self.keys, self.vals, self.V, self.A, self.stamp, self.stats, self.gS, self.gO,
                                 self.bestS, self.closedS, self.closedO, self.hk, self.hv)

    def run(self, time_limit_s: float | None = None) -> bool:
        """Iterate until convergence (True) or the time limit (False)."""
        start = time.perf_counter()
        budget = 16
        pa = self._problem_args
        while True:
            if self.stats[_S_PLOC] == -2:
                self._grow()
                status = _resume_pivot(*pa, self.push, self.keys, self.vals, self.V, self.A, self.stamp, self.stats,
                                       self.st_bad, self.st_loc, self.st_mem, self.st_depth, self.tol)
                if status == STATUS_GROW:
                    self._stack(2 * self.st_bad.size)
                    continue
                if status == STATUS_CONVERGED:
                    self.status = status
                    return True
            status = _run(budget, *pa, self.push, self.pre_ptr, self.pre_idx, self.keys, self.vals, self.V, self.A,
                          self.stamp, self.stats, self.gS, self.gO, self.bestS, self.closedS, self.closedO,
                          self.hk, self.hv, self.st_bad, self.st_loc, self.st_mem, self.st_depth, self.tol, self.log)
            self.status = status
            if status == STATUS_CONVERGED:
                return True
            if status == STATUS_GROW:
                self._grow()
                continue
            if time_limit_s is not None and time.perf_counter() - start >= time_limit_s:
                return False
            budget = min(2 * budget, 4096)

    # -------------------------------------------------------------- results
    def value(self, loc: int, bad: int, mem: int) -> float:
        row = int(_lookup(self.keys, self.vals, np.int64(bad)))
        return float(self.V[row, loc * self.M + mem]) if row >= 0 else float("nan")

    def action(self, loc: int, bad: int, mem: int) -> int:
        row = int(_lookup(self.keys, self.vals, np.int64(bad)))
        if row < 0 or self.A[row, loc * self.M + mem] == ACT_NONE:
            self._search(loc, bad, mem)
            row = int(_lookup(self.keys, self.vals, np.int64(bad)))
        return int(self.A[row, loc * self.M + mem])

    def pivots(self) -> list[tuple[int, int, int]]:
        used = int(min(self.stats[_S_LOGGED], self.log.shape[0]))
        return [tuple(int(v) for v in r) for r in self.log[:used]]

    def policy(self) -> Node:
        """The policy tree, walked over real beliefs (a forgotten site re-sensed repeats its outcome)."""
        n = self.n
        status = [UNKNOWN] * n

        def best_known_landing(loc: int) -> Land:
            prob = self.problem
            goods = [i for i in range(n) if status[i] == GOOD]
            return Land(min(goods, key=lambda i: 0.0 if loc == i + 1 else
                            prob.fly_cost[loc, i + 1] + prob.quicksense_cost[i] + prob.finish_cost[i]))

        def walk(loc: int, mem: int, on_path: frozenset) -> Node:
            bad = sum(1 << i for i in range(n) if status[i] == BAD)
            key = (loc, mem, tuple(status))
            if key in on_path:
                # The projection forgot a good site and would circle back to it forever; land instead.
                return best_known_landing(loc)
            on_path = on_path | {key}
            a = self.action(loc, bad, mem)
            if a == ACT_RETURN:
                return ReturnToBase()
            if a <= ACT_LAND0:
                return Land(ACT_LAND0 - a)
            s = a
            before = status[s]
            branches = []
            for outcome in (GOOD, BAD):
                status[s] = outcome
                next_mem = int(self.push[mem, s]) if outcome == GOOD else mem
                branches.append(walk(s + 1, next_mem, on_path))
            status[s] = before
            return FlyTo(s, branches[0], branches[1])

        return walk(0, 0, frozenset())

    def stats_dict(self) -> dict:
        rows = int(self.stats[_S_ROWS])
        touched = int(np.count_nonzero(np.isfinite(self.V[:rows])))
        searches = int(self.stats[_S_SEARCHES])
        return {
            "iterations": searches,
            "searches": searches,
            "expansions": int(self.stats[_S_EXPANSIONS]),
            "bad_sets": rows,
            "states_touched": touched,
        }


def solve_ppcp(problem: LandingProblem, memory_slots: int = 0, time_limit_s: float | None = None,
               heuristic: str = "pandora") -> Plan:
    start = time.perf_counter()
    solver = PPCPSolver(problem, memory_slots, heuristic)
    converged = solver.run(time_limit_s)
    estimate = solver.value(0, 0, 0)
    policy = solver.policy()
    planning_time = time.perf_counter() - start
    stats = solver.stats_dict()
    stats["tree_nodes"] = tree_size(policy)
    evaluated = expected_cost(problem, policy)
    return Plan(
        algorithm="ppcp",
        memory_slots=solver.k,
        expected_cost=estimate if converged else evaluated,
        converged=converged,
        planning_time_s=planning_time,
        stats=stats,
        policy=policy,
        clear_preferences=problem.clear_preferences,
        evaluated_cost=evaluated,
        extra={"v_start": estimate, "heuristic": heuristic},
    )


def warm_up() -> None:
    """Load (or compile) every numba kernel once, so that later timings are planning only."""
    from planner.problem import random_problem

    for k in (0, 1):
        solver = PPCPSolver(random_problem(12, 0), k)
        solver._stack(2)  # force the stack-growth path too
        solver.run()
        solver.policy()
