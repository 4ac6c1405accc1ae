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
start and pick the deepest state whose best action's one-step backup exceeds
its v (the "search from the parent of the inconsistent hover state" rule):
clearly inconsistent states first, then the deepest unexplored or slightly
inconsistent one. No such state: converged.
"""
from __future__ import annotations

import functools
import itertools
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from planner.plan import Plan
from planner.policy import FlyTo, Land, Node, ReturnToBase, expected_cost, tree_size
from planner.problem import LandingProblem, ProblemError, random_problem

ACT_NONE = -1  # not yet explored
ACT_RETURN = -2
ACT_LAND0 = -3  # land at site i is encoded ACT_LAND0 - i

HEURISTIC_DETERMINISTIC = 0  # cheapest completion assuming every unknown site good (the paper's example)
HEURISTIC_PANDORA = 1  # one exact step + Weitzman's index-rule bound of a relaxed problem

STATUS_CONVERGED, STATUS_BUDGET, STATUS_GROW = 0, 1, 2


# ------------------------------------------------------------------ packed arguments
# cost rows (shape (5, n)): p_good, sense, land + land2goal, quick-sense, return-to-base
_P, _SENSE, _FINISH, _QS, _R2B = range(5)
# stats slots
_SEARCHES, _EXPANSIONS, _ROWS, _KEYS, _WALK, _PLOC, _PBAD, _PMEM, _PHASE, _LOGGED, _STACK_FULL, _TREE = range(12)
_N_STATS = 12
_PHASE_SEARCH, _PHASE_FIND, _PHASE_DONE = 0, 1, 2
# tree rows: kind, site, good child, bad child
_KIND_FLY, _KIND_LAND, _KIND_RETURN = 0, 1, 2

MAX_SITES = 62
_TOLERANCE = 1e-9  # relative: v below its one-step backup by more than this is inconsistent
# Relative inconsistency searched before any unexplored state. Measured on the paper's generator
# (100 instances): 20 sites memoryless 3268 searches (deepest of either, no priority), 639
# (every inconsistency first), 216 (this); 1e-2 and 5e-4 give 279 and 251.
_REPAIR_FIRST = 2e-3
_MAX_ROW_WIDTH = 200_000


# ------------------------------------------------------------------ hash table of bad sets
@njit(cache=True, inline="always")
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


@njit(cache=True, inline="always")
def _has_room(keys, V, stats, rows):
    return stats[_ROWS] + rows <= V.shape[0] and 2 * (stats[_KEYS] + rows) <= keys.size


# ------------------------------------------------------------------ admissible initial values
@njit(cache=True)
def _init_row(row, bad, n, k, heuristic, cost, fly, mem_mask, mem_sites, V, A, stamp):
    """Fill row `row` (bad set `bad`) with admissible values; states with one option get it exactly."""
    M = mem_mask.size
    full = (np.int64(1) << n) - 1
    inf = np.inf
    p, sense, finish, qs, r2b = cost[_P], cost[_SENSE], cost[_FINISH], cost[_QS], cost[_R2B]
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
    # Relaxed problem over the unknown sites U: a leg into s costs at least its cheapest leg from
    # another site of U (every later leg starts at a site sensed later), a good site can be landed
    # on at its finish cost, the return costs at least the cheapest return from U. Its optimum
    # visits U in Weitzman's order of finish + leg_and_sense / p and lands at the first good site:
    # tail[i] is that policy's value from position i on, without[s] its value over U minus s.
    unknown = np.empty(n, np.int64)
    m = 0
    for s in range(n):
        if not (bad >> s) & 1:
            unknown[m] = s
            m += 1
    r_min = inf
    index = np.empty(m)
    step = np.empty(n)
    for i in range(m):
        s = unknown[i]
        r_min = min(r_min, r2b[s])
        leg = inf
        for j in range(m):
            a = unknown[j]
            if a != s and fly[a + 1, s + 1] < leg:
                leg = fly[a + 1, s + 1]
        if leg == inf:
            leg = 0.0
        step[s] = leg + sense[s]
        index[i] = finish[s] + step[s] / p[s] if p[s] > 0.0 else inf
    seq = unknown[:m][np.argsort(index, kind="mergesort")]
    tail = np.empty(m + 1)
    tail[m] = r_min
    for i in range(m - 1, -1, -1):
        s = seq[i]
        tail[i] = step[s] + p[s] * finish[s] + (1.0 - p[s]) * tail[i + 1]
    without = np.empty(n)
    head = 0.0
    survive = 1.0
    for i in range(m):
        s = seq[i]
        without[s] = head + survive * tail[i + 1]
        head += survive * (step[s] + p[s] * finish[s])
        survive *= 1.0 - p[s]
    # With memory a remembered site is a fallback, so the relaxed continuation gets an outside
    # option o (the cheapest remembered finish or return) and Weitzman stops once the index
    # reaches it: after removing the site at position a of seq, opening the first j sites leaves
    # head[a, j] + survive[a, j] * o. The j where seq's index reaches o is found by a scan.
    width = m if k > 0 else 0
    head_wo = np.empty((width, width))
    survive_wo = np.empty((width, width))
    index_wo = np.empty((width, width))
    position = np.empty(n, np.int64)
    if k > 0:
        sorted_index = index[np.argsort(index, kind="mergesort")]
        for a in range(m):
            h, sv, j = 0.0, 1.0, 0
            for i in range(m):
                if i == a:
                    continue
                t = seq[i]
                head_wo[a, j], survive_wo[a, j], index_wo[a, j] = h, sv, sorted_index[i]
                h += sv * (step[t] + p[t] * finish[t])
                sv *= 1.0 - p[t]
                j += 1
            head_wo[a, j], survive_wo[a, j], index_wo[a, j] = h, sv, inf
        for i in range(m):
            position[seq[i]] = i
    for loc in range(n + 1):
        here = loc - 1
        here_good = here >= 0 and not (bad >> here) & 1
        h_memoryless = inf  # first leg exact, the rest bounded by the relaxed problem
        if k == 0:
            for i in range(m):
                s = seq[i]
                if s == here:
                    continue
                if heuristic == HEURISTIC_DETERMINISTIC:
                    cand = fly[loc, s + 1] + sense[s] + finish[s]
                else:
                    cand = fly[loc, s + 1] + sense[s] + p[s] * min(finish[s], tail[0]) + (1.0 - p[s]) * without[s]
                h_memoryless = min(h_memoryless, cand)
        for c in range(M):
            idx = loc * M + c
            stamp[row, idx] = 0
            A[row, idx] = ACT_NONE
            if mem_mask[c] & bad or (loc == 0 and (c != 0 or bad != 0)):
                V[row, idx] = inf
                continue
            best = inf
            best_land = ACT_NONE
            if here_good and (k == 0 or mem_sites[c, 0] == here):
                best = finish[here]
                best_land = ACT_LAND0 - here
            outside = r_min
            for t in range(k):
                r = mem_sites[c, t]
                if r < 0:
                    break
                outside = min(outside, finish[r])
                if r != here:
                    cand = fly[loc, r + 1] + qs[r] + finish[r]
                    if cand < best:
                        best = cand
                        best_land = ACT_LAND0 - r
            h0 = h_memoryless
            targets = 0
            for i in range(m):
                s = seq[i]
                if s == here or (mem_mask[c] >> s) & 1:
                    continue
                targets += 1
                if k > 0:
                    if heuristic == HEURISTIC_DETERMINISTIC:
                        cand = fly[loc, s + 1] + sense[s] + finish[s]
                    else:
                        a = position[s]
                        o_good = min(outside, finish[s])
                        j = 0
                        while index_wo[a, j] < o_good:
                            j += 1
                        w_good = head_wo[a, j] + survive_wo[a, j] * o_good
                        while index_wo[a, j] < outside:
                            j += 1
                        w_bad = head_wo[a, j] + survive_wo[a, j] * outside
                        cand = fly[loc, s + 1] + sense[s] + p[s] * w_good + (1.0 - p[s]) * w_bad
                    h0 = min(h0, cand)
            if targets == 0:  # nothing left to sense: the best landing is the exact value
                A[row, idx] = best_land
                V[row, idx] = best
            else:
                V[row, idx] = min(best, h0)


@njit(cache=True, inline="always")
def _get_row(bad, n, k, heuristic, cost, fly, mem_mask, mem_sites, keys, vals, V, A, stamp, stats):
    i = _slot(keys, bad)
    if keys[i] == bad:
        return vals[i]
    row = stats[_ROWS]
    keys[i] = bad
    vals[i] = row
    stats[_ROWS] += 1
    stats[_KEYS] += 1
    _init_row(row, bad, n, k, heuristic, cost, fly, mem_mask, mem_sites, V, A, stamp)
    return row


# ------------------------------------------------------------------ binary heap (lazy deletion)
@njit(cache=True, inline="always")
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


@njit(cache=True, inline="always")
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


# ------------------------------------------------------------------ ComputePath + UpdateMDP
@njit(cache=True)
def _search(ploc, pbad, pmem, n, k, heuristic, cost, fly, mem_mask, mem_sites, push, pre_ptr, pre_idx,
            keys, vals, V, A, stamp, stats, gS, gO, bestS, closedS, closedO, hk, hv):
    """Backward Dijkstra from the goal over (location, memory) with the pivot's bad set, then
    UpdateMDP along the found path's preferred outcomes. Needs room for n + 1 new rows."""
    M = mem_mask.size
    W = (n + 1) * M
    full = (np.int64(1) << n) - 1
    inf = np.inf
    p, sense, finish, qs, r2b = cost[_P], cost[_SENSE], cost[_FINISH], cost[_QS], cost[_R2B]
    sid = stats[_SEARCHES] + 1
    stats[_SEARCHES] = sid
    row = _get_row(pbad, n, k, heuristic, cost, fly, mem_mask, mem_sites, keys, vals, V, A, stamp, stats)
    size = 0
    # Edges into the goal: land here, land at a remembered site, return when every site is bad.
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
            if s < 0 or (pbad >> s) & 1 or (k > 0 and mem_sites[c, 0] != s):
                continue
            # (S_s, c) is the preferred outcome of sensing s at (O_s, c0) for each c0 with push(c0, s) = c;
            # the bad outcome (S_s, bad + s, c0) lies outside this search and is valued by v.
            sbad = pbad | (np.int64(1) << s)
            slot = _slot(keys, sbad)
            if keys[slot] == sbad:  # checked here, not in _get_row: keeps the hot path free of the call
                brow = vals[slot]
            else:
                brow = _get_row(sbad, n, k, heuristic, cost, fly, mem_mask, mem_sites, keys, vals, V, A, stamp,
                                stats)
            key = c * n + s
            for e in range(pre_ptr[key], pre_ptr[key + 1]):
                c0 = pre_idx[e]
                if mem_mask[c0] & pbad:
                    continue
                v_bad = V[brow, (s + 1) * M + c0]
                # max(): an outcome estimated cheaper than the preferred one must not shortcut the search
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
    stats[_EXPANSIONS] += expansions
    node = target
    while True:
        V[row, node] = gS[node]
        a = bestS[node]
        A[row, node] = a
        if a < 0:
            break
        node = (a + 1) * M + push[node % M, a]


# ------------------------------------------------------------------ pivot selection
@njit(cache=True)
def _find_pivot(n, k, heuristic, cost, fly, mem_mask, mem_sites, push, keys, vals, V, A, stamp, stats, st, tol):
    """Store in stats the next pivot: the deepest state on the current policy whose one-step
    backup exceeds its v by more than _REPAIR_FIRST, else the deepest state that is unexplored
    or inconsistent at all.

    Repair before explore: a clearly inconsistent state saw a value below it grow, so the policy
    above may turn away from that subtree, and exploring the subtree's open leaves first would
    waste searches; tiny inconsistencies rarely switch anything and wait their turn. Walks the
    policy from the start over both outcomes of every sensing action, each projected state once.
    Returns False when the walk ran out of stack or row room (stats[_STACK_FULL]).
    """
    M = mem_mask.size
    p, sense = cost[_P], cost[_SENSE]
    walk = stats[_WALK] + 1
    stats[_WALK] = walk
    cap = st.shape[1]
    st[0, 0] = 0
    st[1, 0] = 0
    st[2, 0] = 0
    st[3, 0] = 0
    st[4, 0] = _get_row(np.int64(0), n, k, heuristic, cost, fly, mem_mask, mem_sites, keys, vals, V, A, stamp, stats)
    top = 1
    open_depth, open_loc, open_bad, open_mem = -1, -1, np.int64(0), 0
    fix_depth, fix_loc, fix_bad, fix_mem = -1, -1, np.int64(0), 0
    while top > 0:
        top -= 1
        bad, loc, c, d, row = st[0, top], st[1, top], st[2, top], st[3, top], st[4, top]
        idx = loc * M + c
        if stamp[row, idx] == walk:
            continue
        stamp[row, idx] = walk
        a = A[row, idx]
        if a == ACT_NONE:
            if d > open_depth:
                open_depth, open_loc, open_bad, open_mem = d, loc, bad, c
            continue
        if a < 0:
            continue
        s = a
        gc = push[c, s]
        sbad = bad | (np.int64(1) << s)
        if top + 2 > cap or not _has_room(keys, V, stats, 2):
            stats[_STACK_FULL] = 1
            return False
        slot = _slot(keys, sbad)
        if keys[slot] == sbad:
            brow = vals[slot]
        else:  # never reached: the search that chose this action valued the bad outcome
            brow = _get_row(sbad, n, k, heuristic, cost, fly, mem_mask, mem_sites, keys, vals, V, A, stamp, stats)
        q = fly[loc, s + 1] + sense[s] + p[s] * V[row, (s + 1) * M + gc] + (1.0 - p[s]) * V[brow, (s + 1) * M + c]
        if q > V[row, idx] + tol * max(1.0, abs(q)):
            if q > V[row, idx] * (1.0 + _REPAIR_FIRST) and d > fix_depth:
                fix_depth, fix_loc, fix_bad, fix_mem = d, loc, bad, c
            elif d > open_depth:
                open_depth, open_loc, open_bad, open_mem = d, loc, bad, c
        st[0, top], st[1, top], st[2, top], st[3, top], st[4, top] = sbad, s + 1, c, d + 1, brow
        st[0, top + 1], st[1, top + 1], st[2, top + 1], st[3, top + 1], st[4, top + 1] = bad, s + 1, gc, d + 1, row
        top += 2
    if fix_loc >= 0:
        stats[_PLOC], stats[_PBAD], stats[_PMEM] = fix_loc, fix_bad, fix_mem
        stats[_PHASE] = _PHASE_SEARCH
    elif open_loc >= 0:
        stats[_PLOC], stats[_PBAD], stats[_PMEM] = open_loc, open_bad, open_mem
        stats[_PHASE] = _PHASE_SEARCH
    else:
        stats[_PHASE] = _PHASE_DONE
    return True


# ------------------------------------------------------------------ the policy over real beliefs
@njit(cache=True)
def _extract(n, k, heuristic, cost, fly, mem_mask, mem_sites, push, pre_ptr, pre_idx, keys, vals, V, A, stamp,
             stats, gS, gO, bestS, closedS, closedO, hk, hv, tree, frames):
    """Write the policy tree, walked over real beliefs, into `tree` (kind, site, good, bad).

    A site sensed again after being forgotten repeats its outcome. A state the policy never
    explored (time limit) gets a search first. If the real state repeats along a path (the
    projection would circle back to a forgotten good site forever), land at the cheapest known
    good site instead. Returns the node count, -1 when `tree` or `frames` is full, -2 when a
    search needs more rows.
    """
    M = mem_mask.size
    finish, qs = cost[_FINISH], cost[_QS]
    cap = tree.shape[1]
    depth_cap = frames.shape[1]
    nodes = 0
    top = 0
    # frame: loc, mem, bad, good (the state the node was decided in), node, phase
    loc, mem, bad, good = 0, 0, np.int64(0), np.int64(0)
    parent, parent_slot = -1, 0
    while True:
        # ---- decide the node for (loc, mem, bad, good)
        if nodes >= cap:
            return -1
        node = nodes
        nodes += 1
        if parent >= 0:
            tree[parent_slot, parent] = node
        repeated = False
        for f in range(top):
            if frames[0, f] == loc and frames[1, f] == mem and frames[2, f] == bad and frames[3, f] == good:
                repeated = True
        if repeated:
            best, site = np.inf, -1
            for i in range(n):
                if (good >> i) & 1:
                    c = finish[i] if loc == i + 1 else fly[loc, i + 1] + qs[i] + finish[i]
                    if c < best:
                        best, site = c, i
            tree[0, node], tree[1, node] = _KIND_LAND, site
        else:
            if not _has_room(keys, V, stats, n + 2):
                return -2
            row = _get_row(bad, n, k, heuristic, cost, fly, mem_mask, mem_sites, keys, vals, V, A, stamp, stats)
            a = A[row, loc * M + mem]
            if a == ACT_NONE:
                _search(loc, bad, mem, n, k, heuristic, cost, fly, mem_mask, mem_sites, push, pre_ptr, pre_idx,
                        keys, vals, V, A, stamp, stats, gS, gO, bestS, closedS, closedO, hk, hv)
                a = A[row, loc * M + mem]
            if a == ACT_RETURN:
                tree[0, node], tree[1, node] = _KIND_RETURN, -1
            elif a <= ACT_LAND0:
                tree[0, node], tree[1, node] = _KIND_LAND, ACT_LAND0 - a
            else:
                tree[0, node], tree[1, node] = _KIND_FLY, a
                if top >= depth_cap:
                    return -1
                frames[0, top], frames[1, top], frames[2, top], frames[3, top] = loc, mem, bad, good
                frames[4, top], frames[5, top] = node, 0
                top += 1
        # ---- move to the next pending outcome
        while top > 0 and frames[5, top - 1] == 2:
            top -= 1
        if top == 0:
            return nodes
        f = top - 1
        node_f = frames[4, f]
        s = tree[1, node_f]
        bit = np.int64(1) << s
        loc = s + 1
        if frames[5, f] == 0:
            frames[5, f] = 1
            mem = push[frames[1, f], s]
            bad, good = frames[2, f] & ~bit, frames[3, f] | bit
            parent, parent_slot = node_f, 2
        else:
            frames[5, f] = 2
            mem = frames[1, f]
            bad, good = frames[2, f] | bit, frames[3, f] & ~bit
            parent, parent_slot = node_f, 3


@njit(cache=True)
def _run(budget, n, k, heuristic, cost, fly, mem_mask, mem_sites, push, pre_ptr, pre_idx, keys, vals, V, A, stamp,
         stats, gS, gO, bestS, closedS, closedO, hk, hv, st, tol, log, tree, frames):
    """Up to `budget` PPCP iterations from the stored phase. Returns a STATUS_* code.

    On convergence the policy tree is extracted into `tree` too (node count in stats[_TREE],
    negative if it did not fit), saving a call.
    """
    for _ in range(budget):
        if stats[_PHASE] == _PHASE_SEARCH:
            if not _has_room(keys, V, stats, n + 2):
                return STATUS_GROW
            if stats[_LOGGED] < log.shape[0]:
                log[stats[_LOGGED], 0] = stats[_PLOC]
                log[stats[_LOGGED], 1] = stats[_PBAD]
                log[stats[_LOGGED], 2] = stats[_PMEM]
                stats[_LOGGED] += 1
            _search(stats[_PLOC], stats[_PBAD], stats[_PMEM], n, k, heuristic, cost, fly, mem_mask, mem_sites,
                    push, pre_ptr, pre_idx, keys, vals, V, A, stamp, stats, gS, gO, bestS, closedS, closedO, hk, hv)
            stats[_PHASE] = _PHASE_FIND
        if not _find_pivot(n, k, heuristic, cost, fly, mem_mask, mem_sites, push, keys, vals, V, A, stamp, stats,
                           st, tol):
            return STATUS_GROW
        if stats[_PHASE] == _PHASE_DONE:
            stats[_TREE] = _extract(n, k, heuristic, cost, fly, mem_mask, mem_sites, push, pre_ptr, pre_idx, keys,
                                    vals, V, A, stamp, stats, gS, gO, bestS, closedS, closedO, hk, hv, tree, frames)
            return STATUS_CONVERGED
    return STATUS_BUDGET


@njit(cache=True)
def _grown(n, keys, vals, V, A, stamp, stats, st):
    """Room for another iteration: more rows, a sparser hash table, a deeper walk stack."""
    need_rows = stats[_ROWS] + 4 * n + 8
    if need_rows > V.shape[0]:
        rows = max(need_rows, 2 * V.shape[0])
        V2 = np.empty((rows, V.shape[1]))
        A2 = np.empty((rows, A.shape[1]), np.int32)
        stamp2 = np.zeros((rows, stamp.shape[1]), np.int64)
        V2[: V.shape[0]] = V
        A2[: A.shape[0]] = A
        stamp2[: stamp.shape[0]] = stamp
        V, A, stamp = V2, A2, stamp2
    need_keys = 2 * (stats[_KEYS] + 4 * n + 8)
    if need_keys > keys.size:
        size = keys.size
        while size < 2 * need_keys:
            size *= 2
        keys, vals = _rehash(keys, vals, size)
    if stats[_STACK_FULL]:
        st = np.empty((5, 2 * st.shape[1]), np.int64)
        stats[_STACK_FULL] = 0
    return keys, vals, V, A, stamp, st


@njit(cache=True)
def _extract_all(n, k, heuristic, cost, fly, mem_mask, mem_sites, push, pre_ptr, pre_idx, keys, vals, V, A, stamp,
                 stats, gS, gO, bestS, closedS, closedO, hk, hv, st, tree, frames):
    """_extract, growing the tree, the frames and the rows until it fits; the count goes to stats[_TREE]."""
    while True:
        count = _extract(n, k, heuristic, cost, fly, mem_mask, mem_sites, push, pre_ptr, pre_idx, keys, vals, V,
                         A, stamp, stats, gS, gO, bestS, closedS, closedO, hk, hv, tree, frames)
        if count >= 0:
            stats[_TREE] = count
            return keys, vals, V, A, stamp, st, tree, frames
        if count == -1:
            tree = np.empty((4, 2 * tree.shape[1]), np.int64)
            frames = np.empty((6, 2 * frames.shape[1]), np.int64)
        keys, vals, V, A, stamp, st = _grown(n, keys, vals, V, A, stamp, stats, st)


@njit(cache=True)
def _drive(budget, n, k, heuristic, cost, fly, mem_mask, mem_sites, push, pre_ptr, pre_idx, keys, vals, V, A, stamp,
           stats, gS, gO, bestS, closedS, closedO, hk, hv, st, tol, log, tree, frames):
    """`budget` iterations, or convergence and then the tree, growing the tables as needed.

    Returns the status and the (possibly reallocated) keys, vals, V, A, stamp, st, tree, frames.
    """
    while True:
        status = _run(budget, n, k, heuristic, cost, fly, mem_mask, mem_sites, push, pre_ptr, pre_idx, keys, vals,
                      V, A, stamp, stats, gS, gO, bestS, closedS, closedO, hk, hv, st, tol, log, tree, frames)
        if status != STATUS_GROW:
            break
        keys, vals, V, A, stamp, st = _grown(n, keys, vals, V, A, stamp, stats, st)
    if status == STATUS_CONVERGED and stats[_TREE] < 0:
        keys, vals, V, A, stamp, st, tree, frames = _extract_all(
            n, k, heuristic, cost, fly, mem_mask, mem_sites, push, pre_ptr, pre_idx, keys, vals, V, A, stamp, stats,
            gS, gO, bestS, closedS, closedO, hk, hv, st, tree, frames)
    return status, keys, vals, V, A, stamp, st, tree, frames


@njit(cache=True)
def _new_state(n, M):
    """Empty tables and workspaces: keys, vals, V, A, stamp, stats, the search's gS, gO, bestS,
    closedS, closedO, heap keys and values, the walk stack, the tree and its frames."""
    W = (n + 1) * M
    heap = W + n * M * (n + 2) + 16
    return (np.full(256, -1, np.int64), np.empty(256, np.int64), np.empty((64, W)), np.empty((64, W), np.int32),
            np.zeros((64, W), np.int64), np.zeros(_N_STATS, np.int64),
            np.empty(W), np.empty(n * M), np.empty(W, np.int32), np.zeros(W, np.int64), np.zeros(n * M, np.int64),
            np.empty(heap), np.empty(heap, np.int64),
            np.empty((5, 256), np.int64), np.empty((4, 4 * n + 4), np.int64), np.empty((6, 2 * n + 4), np.int64))


@njit(cache=True)
def _solve(n, k, heuristic, cost, fly, mem_mask, mem_sites, push, pre_ptr, pre_idx, tol):
    """PPCP to convergence in one call (no time limit): stats, v(start), tree, states touched."""
    keys, vals, V, A, stamp, stats, gS, gO, bestS, closedS, closedO, hk, hv, st, tree, frames = _new_state(
        n, mem_mask.size)
    status, keys, vals, V, A, stamp, st, tree, frames = _drive(
        np.int64(1) << 60, n, k, heuristic, cost, fly, mem_mask, mem_sites, push, pre_ptr, pre_idx, keys, vals, V,
        A, stamp, stats, gS, gO, bestS, closedS, closedO, hk, hv, st, tol, np.zeros((0, 3), np.int64), tree, frames)
    touched = 0
    for r in range(stats[_ROWS]):
        for j in range(V.shape[1]):
            if V[r, j] < np.inf:
                touched += 1
    return stats, V[vals[_slot(keys, np.int64(0))], 0], tree[:, : stats[_TREE]].copy(), touched


@njit(cache=True)
def _lookup(keys, vals, bad):
    i = _slot(keys, bad)
    return vals[i] if keys[i] == bad else -1


# ------------------------------------------------------------------ memory codes
@functools.lru_cache(maxsize=64)
def _memory_tables(n: int, k: int):
    """Codes for ordered tuples of up to k distinct sites (most recent first); code 0 is empty.

    push[c, s]: the code after sensing s good (-1 if s is remembered); pre_ptr/pre_idx: for each
    (code, site), the codes c0 with push[c0, s] == code (CSR).
    """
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
    buckets: list[list[int]] = [[] for _ in range(M * n)]
    for c0 in range(M):
        for s in range(n):
            if push[c0, s] >= 0:
                buckets[push[c0, s] * n + s].append(c0)
    pre_ptr = np.zeros(M * n + 1, np.int64)
    pre_ptr[1:] = np.cumsum([len(b) for b in buckets])
    pre_idx = np.array([c for b in buckets for c in b], np.int64)
    return codes, push, mem_mask, mem_sites, pre_ptr, pre_idx


@dataclass(frozen=True)
class _Model:
    """Kernel arguments describing one problem: (n, k, heuristic, cost, fly, memory tables)."""

    k: int
    M: int
    args: tuple
    memory_pre: tuple


def _model(problem: LandingProblem, memory_slots: int, heuristic: str) -> _Model:
    n, k = problem.n_sites, int(memory_slots)
    if n > MAX_SITES:
        raise ProblemError(f"sites: PPCP handles at most {MAX_SITES} sites, got {n}")
    if k < 0:
        raise ProblemError(f"memory_slots: must be >= 0, got {k}")
    k = min(k, n)
    if heuristic not in ("pandora", "deterministic"):
        raise ValueError(f"heuristic must be 'pandora' or 'deterministic', got {heuristic!r}")
    codes, push, mem_mask, mem_sites, pre_ptr, pre_idx = _memory_tables(n, k)
    M = len(codes)
    if (n + 1) * M > _MAX_ROW_WIDTH:
        raise ProblemError(f"memory_slots: {k} slots over {n} sites make {(n + 1) * M} states per bad set; too many")
    cost = np.empty((5, n))
    cost[_P], cost[_SENSE], cost[_QS], cost[_R2B] = (problem.p_good, problem.sense_cost, problem.quicksense_cost,
                                                    problem.return2base_cost)
    np.add(problem.land_cost, problem.land2goal_cost, out=cost[_FINISH])
    fly = np.ascontiguousarray(problem.fly_cost, dtype=np.float64)
    code = HEURISTIC_PANDORA if heuristic == "pandora" else HEURISTIC_DETERMINISTIC
    return _Model(k, M, (n, k, code, cost, fly, mem_mask, mem_sites, push), (pre_ptr, pre_idx))


class PPCPSolver:
    """PPCP state for one problem: `run()` iterates (anytime), `policy()` extracts the tree."""

    def __init__(self, problem: LandingProblem, memory_slots: int = 0, heuristic: str = "pandora",
                 log_pivots: int = 0):
        model = _model(problem, memory_slots, heuristic)
        self.problem, self.n, self.k, self.M = problem, problem.n_sites, model.k, model.M
        self._model, self._mem_pre = model.args, model.memory_pre
        (self.keys, self.vals, self.V, self.A, self.stamp, self.stats, *workspace, self.st, self._tree,
         self._frames) = _new_state(self.n, self.M)
        self._workspace = tuple(workspace)
        self.log = np.zeros((log_pivots, 3), np.int64)
        self.tol = _TOLERANCE

    def _drive(self, budget: int) -> int:
        (status, self.keys, self.vals, self.V, self.A, self.stamp, self.st, self._tree,
         self._frames) = _drive(budget, *self._model, *self._mem_pre, self.keys, self.vals, self.V, self.A,
                                self.stamp, self.stats, *self._workspace, self.st, self.tol, self.log, self._tree,
                                self._frames)
        return status

    def run(self, time_limit_s: float | None = None) -> bool:
        """Iterate until convergence (True) or until the time limit has passed (False)."""
        if time_limit_s is None:
            return self._drive(1 << 60) == STATUS_CONVERGED
        start = time.perf_counter()
        budget = 16
        while self._drive(budget) != STATUS_CONVERGED:
            if time.perf_counter() - start >= time_limit_s:
                return False
            budget = min(2 * budget, 4096)
        return True

    @property
    def converged(self) -> bool:
        return bool(self.stats[_PHASE] == _PHASE_DONE)

    def value(self, loc: int, bad: int, mem: int) -> float:
        """Current v of a projected state (NaN if its bad set was never touched)."""
        row = int(_lookup(self.keys, self.vals, np.int64(bad)))
        return float(self.V[row, loc * self.M + mem]) if row >= 0 else float("nan")

    def initial_values(self, bad: int) -> np.ndarray:
        """The admissible v-values PPCP starts from for a bad set, indexed [location, memory code]."""
        W = (self.n + 1) * self.M
        V, A, stamp = np.empty((1, W)), np.empty((1, W), np.int32), np.zeros((1, W), np.int64)
        n, k, heuristic, cost, fly, mem_mask, mem_sites, _ = self._model
        _init_row(0, np.int64(bad), n, k, heuristic, cost, fly, mem_mask, mem_sites, V, A, stamp)
        return V[0].reshape(self.n + 1, self.M)

    def pivots(self) -> list[tuple[int, int, int]]:
        """(location, bad bitmask, memory code) of the first `log_pivots` searches."""
        used = int(min(self.stats[_LOGGED], self.log.shape[0]))
        return [tuple(int(v) for v in r) for r in self.log[:used]]

    def policy(self) -> Node:
        """The policy tree over real beliefs (extracted on convergence, or now when anytime)."""
        if not self.converged:
            (self.keys, self.vals, self.V, self.A, self.stamp, self.st, self._tree,
             self._frames) = _extract_all(*self._model, *self._mem_pre, self.keys, self.vals, self.V, self.A,
                                          self.stamp, self.stats, *self._workspace, self.st, self._tree, self._frames)
        return _build_tree(self._tree[:, : self.stats[_TREE]])

    def stats_dict(self) -> dict:
        rows = int(self.stats[_ROWS])
        return _stats_dict(self.stats, int(np.count_nonzero(np.isfinite(self.V[:rows]))))


def _stats_dict(stats: np.ndarray, touched: int) -> dict:
    searches = int(stats[_SEARCHES])
    return {"iterations": searches, "searches": searches, "expansions": int(stats[_EXPANSIONS]),
            "bad_sets": int(stats[_ROWS]), "states_touched": touched}


def _build_tree(tree: np.ndarray) -> Node:
    """Policy nodes from the kernel's (kind, site, good child, bad child) rows; node 0 is the root."""
    kind, site, good, bad = tree.tolist()
    leaves: dict[int, Node] = {}  # leaves are immutable: one object per distinct leaf

    def build(i: int) -> Node:
        if kind[i] == _KIND_FLY:
            return FlyTo(site[i], build(good[i]), build(bad[i]))
        key = site[i] if kind[i] == _KIND_LAND else -1
        leaf = leaves.get(key)
        if leaf is None:
            leaf = leaves[key] = Land(key) if key >= 0 else ReturnToBase()
        return leaf

    return build(0)


def solve_ppcp(problem: LandingProblem, memory_slots: int = 0, time_limit_s: float | None = None,
               heuristic: str = "pandora") -> Plan:
    """PPCP to convergence, or the best policy when `time_limit_s` runs out (`converged` False)."""
    start, cpu_start = time.perf_counter(), time.thread_time()
    if time_limit_s is None:  # one kernel call does it all
        model = _model(problem, memory_slots, heuristic)
        raw_stats, estimate, tree, touched = _solve(*model.args, *model.memory_pre, _TOLERANCE)
        converged, policy, slots = True, _build_tree(tree), model.k
        stats = _stats_dict(raw_stats, touched)
    else:
        solver = PPCPSolver(problem, memory_slots, heuristic)
        slots = solver.k
        converged = solver.run(time_limit_s)
        policy = solver.policy()
        estimate = solver.value(0, 0, 0)
        stats = solver.stats_dict()
    planning_time, planning_cpu_time = time.perf_counter() - start, time.thread_time() - cpu_start
    stats["tree_nodes"] = tree_size(policy)
    evaluated = expected_cost(problem, policy)
    return Plan(
        algorithm="ppcp",
        memory_slots=slots,
        expected_cost=float(estimate) if converged else evaluated,
        converged=converged,
        planning_time_s=planning_time,
        stats=stats,
        policy=policy,
        clear_preferences=problem.clear_preferences,
        evaluated_cost=evaluated,
        extra={"v_start": float(estimate), "heuristic": heuristic, "planning_cpu_time_s": planning_cpu_time},
    )


def warm_up() -> None:
    """Load (or compile) every numba kernel once, so that later timings measure planning only."""
    for k in (0, 1):
        solve_ppcp(random_problem(12, 0), k)
        solver = PPCPSolver(random_problem(12, 0), k)
        solver.st = np.empty((5, 2), np.int64)  # exercise the growth paths too
        solver.run()
        solver.policy()
    solver = PPCPSolver(random_problem(12, 1), 0)
    solver.run(time_limit_s=0.0)
    solver.policy()
