"""The numba core of A* (and its variants): one search per query, no corner cutting
unless asked; the workspaces are reused across queries (stamped marks instead of
clearing)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from wpn_jax.actions import COL_STEPS, DIAGONAL_STEPS, ROW_STEPS
from wpn_jax.astar.heap import (
    _BASE_MASK,
    _KEY_MAX,
    _POS_MASK,
    _REOPENED,
    _TIE_BITS,
    _TIE_MASK,
    _TIE_SCALE,
    _compact_heap,
    _pop_root,
    _sift_down,
    _sift_up,
)

# A closed cell opens again only for a g shorter by more than a relative 1e-10: the same
# steps summed in another order differ by float noise below that (about steps x 1.1e-16),
# genuinely shorter paths by more (with costs 1 and sqrt(2): at least about 1 / (3 g**2)).
_REOPEN_BELOW = 1.0 - 1e-10
_CONSISTENCY_TOL = 1e-9  # is_consistent: float rounding allowed, relative to h(a)
_ESTIMATE_MAX = 1e12  # larger per-cell estimates would leave the keys' f no resolution
# The action table as compile-time constants of the kernel.
_DR, _DC, _DIAG = ROW_STEPS, COL_STEPS, DIAGONAL_STEPS


@njit(cache=True, nogil=True, inline="always")
def _priority(g, h, weight, greedy, fscale):
    if greedy:  # f = h; ties towards larger g
        tie = _TIE_MASK - min(np.int64(g * _TIE_SCALE), _TIE_MASK)
        return (np.int64(h * fscale + 0.5) << _TIE_BITS) | tie
    tie = min(np.int64(h * _TIE_SCALE + 0.5), _TIE_MASK)
    return (np.int64((g + weight * h) * fscale + 0.5) << _TIE_BITS) | tie


@njit(cache=True, nogil=True, inline="always")
def _estimate(a, b, coef):
    """A named heuristic (its coefficients in HEURISTICS) at offset |dr|, |dc| = a, b."""
    c_max, c_min, c_euclid = coef
    h = c_max * max(a, b) + c_min * min(a, b)
    if c_euclid != 0.0:  # the square root only where it is used
        h += c_euclid * math.sqrt(a * a + b * b)
    return h


@njit(cache=True, nogil=True)
def _fill_estimates(goal_row, goal_col, coef, out):
    for r in range(out.shape[0]):
        for c in range(out.shape[1]):
            out[r, c] = _estimate(abs(r - goal_row), abs(c - goal_col), coef)


@njit(cache=True, nogil=True, inline="always")
def _move_blocked(blocked, p, dr, dc, wp, isdiag, cc):
    """Whether the move from p by (dr, dc) is illegal: onto an obstacle (or the border),
    or, without corner cutting, a diagonal past one (the Moving AI rule: a diagonal needs
    both straight cells free)."""
    if blocked[p + dr * wp + dc]:
        return True
    return isdiag and not cc and (blocked[p + dr * wp] or blocked[p + dc])


@njit(cache=True, nogil=True)
def _fill_blocked(grid, blocked, wp):
    """Copy the grid into the padded buffer (its border stays blocked)."""
    h, w = grid.shape
    for r in range(h):
        src, dst = grid[r], blocked[(r + 1) * wp + 1:(r + 1) * wp + 1 + w]
        for c in range(w):  # an explicit loop over views: LLVM vectorises it
            dst[c] = src[c]


@njit(cache=True, nogil=True, inline="always")
def _relax_children(p, wp, inv_wp, t_rc, opts, hmap, ws, closed, ck, cq, new_at, general):
    """Update g and parent of p's improvable neighbours and fill their keys into ck, cq;
    new ones go to the generated list ``ws[7]`` from ``new_at`` on. ``general`` (a
    compile-time constant, see _search): per-cell estimates and re-opening may be on.

    Returns (how many, index of the smallest key, how many were new).
    """
    diag, cc, weight, greedy, tie_xor, tie_and, coef, reopen, fscale = opts
    blocked, g, parent, mark = ws[0], ws[1], ws[2], ws[3]
    # row, col of p without an integer division (slow on this hot path)
    pr = np.int64(p * inv_wp)
    pr += (pr + 1) * wp <= p
    pr -= pr * wp > p
    pc, gp = p - pr * wp, g[p]
    m = best = new = 0
    for k in range(8):
        dr, dc, isdiag = _DR[k], _DC[k], _DIAG[k]
        if _move_blocked(blocked, p, dr, dc, wp, isdiag, cc):
            continue
        q = p + dr * wp + dc
        mq = mark[q]
        if mq == closed and not (general and reopen):
            continue  # final under a consistent heuristic (weighted A*: w-bounded then)
        ng = gp + (diag if isdiag else 1.0)
        if mq == closed:  # a shorter path opens it again: admissible stays optimal
            if ng >= g[q] * _REOPEN_BELOW:
                continue
            mark[q] = closed | _REOPENED
        elif mq > closed:
            if ng >= g[q]:
                continue
        else:
            ws[7][new_at + new] = q  # the cells generated so far, for the masks
            new += 1
            if general:
                mark[q] = closed  # seen, no heap position yet, not re-opened
        g[q] = ng
        parent[q] = p
        if general and hmap.shape[0]:  # per-cell estimates
            hq = hmap[pr + dr - 1, pc + dc - 1]
        else:
            hq = _estimate(abs(pr + dr - t_rc[0]), abs(pc + dc - t_rc[1]), coef)
        # xor with _TIE_MASK maps tie bits t to _TIE_MASK - t: the opposite preference.
        ck[m] = (_priority(ng, hq, weight, greedy, fscale) ^ tie_xor) & tie_and
        cq[m] = q
        if ck[m] < ck[best]:
            best = m
        m += 1
    return m, best, new


@njit(cache=True, nogil=True, inline="always")
def _search(ws, wp, s, t, opts, hmap, general):
    """A* from s to t (padded flat indices). Called with ``general`` a constant
    (_search_named, _search_general), so the named heuristics' search compiles without
    re-opening, re-expansion counts and per-cell estimates.

    Returns (found, expanded, generated, expansions, closed).
    """
    g, mark, state, hkey, hidx = ws[1], ws[3], ws[4], ws[5], ws[6]
    if state[0] >= 2**30:  # generation numbers about to overflow: forget all stamps
        mark[:] = 0
        state[0] = 0
    state[0] += 1
    closed = state[0] << 32
    t_rc, inv_wp, cap = (t // wp, t % wp), 1.0 / wp, hkey.shape[0]
    g[s] = 0.0
    mark[s] = closed | 1
    ws[7][0] = s
    hkey[0], hidx[0], hkey[1] = 0, s, _KEY_MAX
    ck, cq = np.empty(8, np.int64), np.empty(8, np.int64)
    n, expanded, generated, expansions = 1, 0, 1, 0
    while n > 0:
        if general and n + 8 > cap:  # the next expansion might not fit (re-expansions)
            n = _compact_heap(hkey, hidx, n, mark, closed)
        p = hidx[0]
        mp = mark[p]
        if mp == closed:  # a stale entry of a cell already expanded
            n = _pop_root(hkey, hidx, n)
            continue
        mark[p] = closed
        expansions += 1
        expanded += (1 - ((mp >> 31) & 1)) if general else 1  # a re-expansion: no new cell
        if p == t:
            return True, expanded, generated, expansions, closed
        m, best, new = _relax_children(p, wp, inv_wp, t_rc, opts, hmap, ws, closed, ck, cq,
                                       generated, general)
        generated += new
        if m == 0:
            n = _pop_root(hkey, hidx, n)
            continue
        # The best child often belongs at the root: taking the root's place saves the
        # pop's sift-down and the child's sift-up (tie-breaking towards larger g makes
        # this common). This stays inline: as a numba helper it ran 1.5x slower.
        # (mark & _BASE_MASK: the stamp, and the flag of a re-opened cell.)
        q = cq[best]
        base = (mark[q] & _BASE_MASK) if general else closed
        mark[q] = base | (_sift_down(hkey, hidx, n, ck[best], q) + 1)
        for j in range(m):
            q = cq[j]
            if j == best:
                continue
            mq = mark[q]
            base = (mq & _BASE_MASK) if general else closed
            i = (mq & _POS_MASK) - 1
            if 0 <= i < n and hidx[i] == q:
                # q's entry is still in its slot: decrease it in place. A key that is not
                # smaller (greedy: g is only the tie) means that entry pops first anyway.
                if ck[j] < hkey[i]:
                    mark[q] = base | (_sift_up(hkey, hidx, i, ck[j], q) + 1)
            else:  # lazy deletion: an old entry, if any, is skipped when popped
                mark[q] = base | (_sift_up(hkey, hidx, n, ck[j], q) + 1)
                n += 1
                hkey[n] = _KEY_MAX
    return False, expanded, generated, expansions, closed


@njit(cache=True, nogil=True)
def _search_named(ws, wp, s, t, opts, hmap):
    return _search(ws, wp, s, t, opts, hmap, False)


@njit(cache=True, nogil=True)
def _search_general(ws, wp, s, t, opts, hmap):
    return _search(ws, wp, s, t, opts, hmap, True)


@njit(cache=True, nogil=True)
def _walk_path(parent, s, t, wp, out):
    """Write the path s..t as (row, col) into out (as many cells as fit); return its size."""
    count, p = 1, t
    while p != s:
        p = parent[p]
        count += 1
    _write_back(parent, s, t, wp, out, count - 1, True)
    return count


@njit(cache=True, nogil=True, inline="always")
def _write_back(parent, s, t, wp, out, i, with_start):
    """Write the path from t back towards s as (row, col) into out[i], out[i - 1], ...
    (the rows past its end skipped), s itself only ``with_start``."""
    p = t
    while p != s:
        if i < out.shape[0]:
            out[i, 0], out[i, 1] = p // wp - 1, p % wp - 1
        p = parent[p]
        i -= 1
    if with_start and i < out.shape[0]:
        out[i, 0], out[i, 1] = s // wp - 1, s % wp - 1


@njit(cache=True, nogil=True)
def _write_masks(ws, generated, closed, wp, emask, gmask):
    """Mark the search's generated cells (the first ``generated`` of ``ws[7]``) and the
    expanded ones among them in the all-False masks: O(generated), not O(H * W), which
    matters for the waypoint loop's many short segments."""
    mark, cells = ws[3], ws[7]
    for j in range(generated):
        p = cells[j]
        r, c = p // wp - 1, p % wp - 1
        gmask[r, c] = True
        emask[r, c] = mark[p] == closed or (mark[p] & _REOPENED) != 0


@njit(cache=True, nogil=True, inline="always")
def _searched(ws, wp, s, t, opts, hmap, general):
    if general:
        return _search_general(ws, wp, s, t, opts, hmap)
    return _search_named(ws, wp, s, t, opts, hmap)


@njit(cache=True, nogil=True, inline="always")
def _plan_one_body(grid, s, t, opts, hmap, ws, want_masks, emask, gmask, general):
    wp = grid.shape[1] + 2
    _fill_blocked(grid, ws[0], wp)
    si, ti = (s[0] + 1) * wp + s[1] + 1, (t[0] + 1) * wp + t[1] + 1
    found, expanded, generated, expansions, closed = _searched(ws, wp, si, ti, opts, hmap,
                                                               general)
    if want_masks:
        _write_masks(ws, generated, closed, wp, emask, gmask)
    if not found:
        return False, np.inf, np.empty((0, 2), np.int32), expanded, generated, expansions
    path = np.empty((_walk_path(ws[2], si, ti, wp, np.empty((0, 2), np.int32)), 2), np.int32)
    _walk_path(ws[2], si, ti, wp, path)
    return True, ws[1][ti], path, expanded, generated, expansions


@njit(cache=True, nogil=True)
def _plan_one(grid, s, t, opts, hmap, ws, want_masks, emask, gmask):
    return _plan_one_body(grid, s, t, opts, hmap, ws, want_masks, emask, gmask, False)


@njit(cache=True, nogil=True)
def _plan_one_general(grid, s, t, opts, hmap, ws, want_masks, emask, gmask):
    return _plan_one_body(grid, s, t, opts, hmap, ws, want_masks, emask, gmask, True)


@njit(cache=True, nogil=True, inline="always")
def _plan_many_body(grids, starts, goals, active, opts, hmaps, ws, want_masks, out, general):
    success, length, expanded, generated, expansions, emask, gmask, path, path_len = out
    wp = grids.shape[2] + 2
    filled = -1
    for i in range(starts.shape[0]):
        if not active[i]:
            continue
        gi = 0 if grids.shape[0] == 1 else i
        if gi != filled:  # a shared grid is copied once for the whole batch
            _fill_blocked(grids[gi], ws[0], wp)
            filled = gi
        si = (starts[i, 0] + 1) * wp + starts[i, 1] + 1
        ti = (goals[i, 0] + 1) * wp + goals[i, 1] + 1
        hmap = hmaps[0 if hmaps.shape[0] == 1 else i]
        found, expanded[i], generated[i], expansions[i], closed = _searched(
            ws, wp, si, ti, opts, hmap, general)
        if want_masks:
            _write_masks(ws, generated[i], closed, wp, emask[i], gmask[i])
        if found:
            success[i] = True
            length[i] = ws[1][ti]
            path_len[i] = _walk_path(ws[2], si, ti, wp, path[i])


@njit(cache=True, nogil=True)
def _plan_many(grids, starts, goals, active, opts, hmaps, ws, want_masks, out):
    _plan_many_body(grids, starts, goals, active, opts, hmaps, ws, want_masks, out, False)


@njit(cache=True, nogil=True)
def _plan_many_general(grids, starts, goals, active, opts, hmaps, ws, want_masks, out):
    _plan_many_body(grids, starts, goals, active, opts, hmaps, ws, want_masks, out, True)


@njit(cache=True, nogil=True)
def _fill_blocked_bits(bits, h, w, blocked, wp):
    """Copy a map packed as bits (``pack_cells``: row-major, a byte's first cell in its
    high bit) into the padded buffer, so that the host never unpacks whole batches."""
    for r in range(h):
        row = (r + 1) * wp + 1
        for c in range(w):
            j = r * w + c
            blocked[row + c] = (bits[j >> 3] >> (7 - (j & 7))) & 1 != 0


@njit(cache=True, nogil=True)
def _or_bits(ws, generated, closed, wp, w, ebits, gbits):
    """OR the search's generated cells, and the expanded ones among them, into a map's
    unions as bits: O(generated), no per-search mask."""
    mark, cells = ws[3], ws[7]
    for j in range(generated):
        p = cells[j]
        cell = (p // wp - 1) * w + p % wp - 1
        bit = np.uint8(0x80 >> (cell & 7))
        gbits[cell >> 3] |= bit
        if mark[p] == closed or (mark[p] & _REOPENED) != 0:
            ebits[cell >> 3] |= bit


@njit(cache=True, nogil=True)
def _plan_segments(grid_bits, h, w, which, seg, starts, goals, opts, hmap, ws, out):
    """Octile A* for segments ``(which[i], seg[i])`` of maps packed as bits (one shared
    row, or one a map; ``which`` ascending, so each map is unpacked once), writing each
    result at its (map, segment), appending its path to its map's walk and OR-ing its
    searched cells into its map's unions."""
    success, length, expansions, path, path_len, ebits, gbits, walk = out
    wp = w + 2
    filled = -1
    walked = 0  # cells of the current map's walk so far
    for i in range(which.shape[0]):
        b, k = which[i], seg[i]
        gi = 0 if grid_bits.shape[0] == 1 else b
        if gi != filled:
            _fill_blocked_bits(grid_bits[gi], h, w, ws[0], wp)
            filled = gi
        if i == 0 or which[i - 1] != b:
            walked = 0
        si = (starts[i, 0] + 1) * wp + starts[i, 1] + 1
        ti = (goals[i, 0] + 1) * wp + goals[i, 1] + 1
        found, _, generated, expansions[b, k], closed = _search_named(ws, wp, si, ti, opts,
                                                                      hmap)
        _or_bits(ws, generated, closed, wp, w, ebits[b], gbits[b])
        if found:
            success[b, k] = True
            length[b, k] = ws[1][ti]
            count = _walk_path(ws[2], si, ti, wp, path[b, k])
            path_len[b, k] = count
            # Onto the map's walk, its first cell left out (the one before's last).
            _write_back(ws[2], si, ti, wp, walk[b], walked + count - 2, False)
            walked += count - 1


@njit(cache=True, nogil=True)
def _inconsistent_moves(blocked, h, wp, diag, cc):
    """Over the legal moves a -> b between free cells: how many have h(a) > c(a, b) + h(b)
    beyond float rounding, the largest such excess, and its a and b (padded indices)."""
    count, worst, worst_a, worst_b = 0, 0.0, -1, -1
    for r in range(h.shape[0]):
        for c in range(h.shape[1]):
            a = (r + 1) * wp + c + 1
            if blocked[a]:
                continue
            for k in range(8):
                dr, dc, isdiag = _DR[k], _DC[k], _DIAG[k]
                if _move_blocked(blocked, a, dr, dc, wp, isdiag, cc):
                    continue
                excess = h[r, c] - (diag if isdiag else 1.0) - h[r + dr, c + dc]
                if excess > _CONSISTENCY_TOL * (1.0 + h[r, c]):
                    count += 1
                    if excess > worst:
                        worst, worst_a, worst_b = excess, a, a + dr * wp + dc
    return count, worst, worst_a, worst_b
