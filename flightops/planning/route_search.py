"""Compiled local search for the visiting order: 2-opt and Or-opt over neighbour lists, iterated.

The route is an array ``[start, targets..., end]`` with both ends fixed (the tour module explains
the ``end``: a copy of the start, or a "free end"). The moves:

* **2-opt**: remove two edges, reconnect by reversing the part between them.
* **Or-opt**: move a run of 1-3 consecutive entries, in either orientation, into another gap.

Both are searched the way fast TSP heuristics are (Bentley 1992; Johnson and McGeoch 1997):

* **neighbour lists**: a move must make a new edge from a city to one of its ``K`` nearest
  (``K = 10``), and the lists are scanned in order of distance only while the new edge is shorter
  than the one it replaces (the gain criterion), so one city's scan is O(K), not O(T);
* **don't-look bits**: only the cities in a queue are scanned; a city leaves the queue when no
  move from it improves the route, and the ends of every applied move (and of every kick) join it.

The iterated search kicks the best route by a **segment swap** (A B C D -> A C B D: a double
bridge whose three cuts lie within 50 entries of each other, so the kick is local and the local
search repairs it with few moves), runs the queue of the six cities at the cuts, and keeps the
result if it is shorter (Applegate, Cook and Rohe 2003 show local kicks outperform random ones
on large instances). Each kick costs O(T) (copying the route) plus a few scans.

Everything is numba-compiled (``cache=True``: compiled once per machine). The random kick
positions are drawn by the caller from its ``numpy.random.Generator``, so a seed fixes the result.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: candidate neighbours per city
NEIGHBOURS = 10
#: how far apart (entries) the three cuts of a kick may be
KICK_SPAN = 50
_EPS = 1e-9


def neighbour_lists(matrix: np.ndarray, count: int = NEIGHBOURS) -> np.ndarray:
    """Each city's ``count`` nearest others, nearest first, shape (n, min(count, n-1)), int64."""
    n = matrix.shape[0]
    k = max(1, min(count, n - 1))
    masked = np.array(matrix, dtype=float)
    np.fill_diagonal(masked, np.inf)
    nearest = np.argpartition(masked, k - 1, axis=1)[:, :k] if k < n - 1 else np.argsort(masked, axis=1)[:, :k]
    order = np.argsort(np.take_along_axis(masked, nearest, axis=1), axis=1, kind="stable")
    return np.ascontiguousarray(np.take_along_axis(nearest, order, axis=1), dtype=np.int64)


@njit(cache=True)
def _route_cost(matrix, route):
    total = 0.0
    for i in range(len(route) - 1):
        total += matrix[route[i], route[i + 1]]
    return total


@njit(cache=True)
def _reverse(route, pos, i, j):
    """Reverse ``route[i..j]`` in place and update ``pos``."""
    while i < j:
        a, b = route[i], route[j]
        route[i], route[j] = b, a
        pos[b], pos[a] = i, j
        i += 1
        j -= 1


@njit(cache=True)
def _push(city, queue, queued, tail, size):
    if not queued[city]:
        queued[city] = True
        queue[tail % size] = city
        return tail + 1
    return tail


@njit(cache=True)
def _try_two_opt(matrix, route, pos, neigh, a, queue, queued, tail):
    """One improving 2-opt move that makes an edge from ``a`` to a neighbour; -> (applied, tail)."""
    n = len(route)
    size = n
    i = pos[a]
    for step in (1, -1):  # the edge to a's successor, then to its predecessor
        if not 0 <= i + step <= n - 1:
            continue
        b = route[i + step]
        d_ab = matrix[a, b]
        for k in range(neigh.shape[1]):
            c = neigh[a, k]
            d_ac = matrix[a, c]
            if d_ac >= d_ab - _EPS:
                break
            j = pos[c]
            if not 0 <= j + step <= n - 1:
                continue
            d = route[j + step]
            if c == b or d == a:
                continue
            delta = d_ac + matrix[b, d] - d_ab - matrix[c, d]
            if delta < -_EPS:
                # new edges a-c and b-d: reverse the part between them
                lo, hi = min(i, j), max(i, j)
                if step == 1:
                    _reverse(route, pos, lo + 1, hi)
                else:
                    _reverse(route, pos, lo, hi - 1)
                for city in (a, b, c, d):
                    tail = _push(city, queue, queued, tail, size)
                return True, tail
    return False, tail


@njit(cache=True)
def _move_run(route, pos, s, e, gap, reverse, buffer):
    """Move ``route[s..e]`` (reversed if asked) into the gap after position ``gap`` (outside s-1..e)."""
    length = e - s + 1
    for k in range(length):
        buffer[k] = route[e - k] if reverse else route[s + k]
    if gap > e:
        for p in range(e + 1, gap + 1):
            route[p - length] = route[p]
            pos[route[p - length]] = p - length
        first = gap - length + 1
    else:
        for p in range(s - 1, gap, -1):
            route[p + length] = route[p]
            pos[route[p + length]] = p + length
        first = gap + 1
    for k in range(length):
        route[first + k] = buffer[k]
        pos[buffer[k]] = first + k


@njit(cache=True)
def _try_or_opt(matrix, route, pos, neigh, a, queue, queued, tail, buffer):
    """One improving Or-opt move of a run of 1-3 that starts or ends at ``a``; -> (applied, tail)."""
    n = len(route)
    i = pos[a]
    if i < 1 or i > n - 2:
        return False, tail
    for length in range(1, 4):
        for side in range(2):  # the run starts at a (side 0) or ends at a (side 1)
            if side == 1 and length == 1:
                continue
            s = i if side == 0 else i - length + 1
            e = s + length - 1
            if s < 1 or e > n - 2:
                continue
            f, l = route[s], route[e]
            p, q = route[s - 1], route[e + 1]
            removal = matrix[p, f] + matrix[l, q] - matrix[p, q]
            if removal <= _EPS:
                continue
            for end in range(2):  # the new edge is from the run's first (f) or last (l) entry
                x = f if end == 0 else l
                y = l if end == 0 else f
                for k in range(neigh.shape[1]):
                    c = neigh[x, k]
                    d_xc = matrix[x, c]
                    if d_xc >= removal - _EPS:
                        break
                    j = pos[c]
                    if s <= j <= e:
                        continue
                    # c - x ... y - c2 with the gap after c, or c0 - y ... x - c with the gap before c
                    for which in range(2):
                        gap = j if which == 0 else j - 1
                        if gap < 0 or gap > n - 2 or (s - 1 <= gap <= e):
                            continue
                        other = route[gap + 1] if which == 0 else route[gap]
                        added = d_xc + matrix[y, other] - matrix[c, other]
                        if added - removal < -_EPS:
                            first_after_left = x if which == 0 else y
                            reverse = first_after_left != f
                            _move_run(route, pos, s, e, gap, reverse, buffer)
                            for city in (p, q, f, l, c, other):
                                tail = _push(city, queue, queued, tail, n)
                            return True, tail
    return False, tail


@njit(cache=True)
def _run_queue(matrix, route, pos, neigh, queue, queued, head, tail, buffer):
    """Scan queued cities until no move improves from any of them (2-opt first, then Or-opt)."""
    n = len(route)
    while head < tail:
        a = queue[head % n]
        head += 1
        queued[a] = False
        while True:
            moved, tail = _try_two_opt(matrix, route, pos, neigh, a, queue, queued, tail)
            if moved:
                continue
            moved, tail = _try_or_opt(matrix, route, pos, neigh, a, queue, queued, tail, buffer)
            if not moved:
                break
    return head, tail


@njit(cache=True)
def _search(matrix, route, neigh, kick_draws, stall_kicks):
    """Local search to a local optimum, then kicks -> (best route, kicks made)."""
    n = len(route)
    pos = np.empty(n, dtype=np.int64)
    for p in range(n):
        pos[route[p]] = p
    queue = np.empty(n, dtype=np.int64)
    queued = np.zeros(n, dtype=np.bool_)
    buffer = np.empty(3, dtype=np.int64)
    head, tail = 0, 0
    for p in range(n):
        tail = _push(route[p], queue, queued, tail, n)
    head, tail = _run_queue(matrix, route, pos, neigh, queue, queued, head, tail, buffer)
    best = route.copy()
    best_pos = pos.copy()
    best_cost = _route_cost(matrix, best)
    inner = n - 2
    kicks = 0
    stall = 0
    span = min(inner, KICK_SPAN)
    for draw in range(kick_draws.shape[0]):
        if stall >= stall_kicks:
            break
        kicks += 1
        # three cuts within ``span`` entries: B = route[p1..p2-1], C = route[p2..p3-1] swap places
        p1 = 1 + int(kick_draws[draw, 0] * (inner - 2))
        room = min(span, n - 1 - p1)
        if room < 2:
            stall += 1
            continue
        l1 = 1 + int(kick_draws[draw, 1] * (room - 1))
        l2 = 1 + int(kick_draws[draw, 2] * (room - l1))
        if l1 + l2 > room:
            l2 = room - l1
        p2 = p1 + l1
        p3 = p2 + l2
        segment = route[p1:p3].copy()
        for k in range(l2):
            route[p1 + k] = segment[l1 + k]
        for k in range(l1):
            route[p1 + l2 + k] = segment[k]
        for p in range(p1, p3):
            pos[route[p]] = p
        for p in (p1 - 1, p1, p1 + l2 - 1, p1 + l2, p3 - 1, p3):
            tail = _push(route[p], queue, queued, tail, n)
        head, tail = _run_queue(matrix, route, pos, neigh, queue, queued, head, tail, buffer)
        cost = _route_cost(matrix, route)
        if cost < best_cost - _EPS:
            best_cost = cost
            best[:] = route
            best_pos[:] = pos
            stall = 0
        else:
            route[:] = best
            pos[:] = best_pos
            stall += 1
    return best, kicks


#: routes with at most this many inner entries are solved exactly (Held-Karp) instead
EXACT_INNER = 12


@njit(cache=True)
def _held_karp(matrix, route):
    """The shortest route through the inner entries of ``route`` with its ends fixed (exact DP).

    Held and Karp (1962): ``cost[S, j]`` is the shortest path from the start through the set S
    ending at j; O(2^m m^2) for m inner entries, so only for m <= ``EXACT_INNER``.
    """
    n = len(route)
    m = n - 2
    inner = route[1:n - 1]
    start, end = route[0], route[n - 1]
    full = 1 << m
    cost = np.full((full, m), np.inf)
    parent = np.full((full, m), -1, dtype=np.int64)
    for j in range(m):
        cost[1 << j, j] = matrix[start, inner[j]]
    for subset in range(1, full):
        for j in range(m):
            if not (subset >> j) & 1:
                continue
            here = cost[subset, j]
            if here == np.inf:
                continue
            for k in range(m):
                if (subset >> k) & 1:
                    continue
                nxt = subset | (1 << k)
                value = here + matrix[inner[j], inner[k]]
                if value < cost[nxt, k]:
                    cost[nxt, k] = value
                    parent[nxt, k] = j
    best_j, best = 0, np.inf
    for j in range(m):
        value = cost[full - 1, j] + matrix[inner[j], end]
        if value < best:
            best, best_j = value, j
    out = route.copy()
    subset, j = full - 1, best_j
    for p in range(m, 0, -1):
        out[p] = inner[j]
        previous = parent[subset, j]
        subset &= ~(1 << j)
        j = previous
    return out


def improve_route(matrix: np.ndarray, route: np.ndarray, rng: np.random.Generator, max_kicks: int,
                  stall_kicks: int, exact_inner: int = EXACT_INNER) -> tuple[np.ndarray, int]:
    """The route (ends fixed) improved by 2-opt and Or-opt, then up to ``max_kicks`` kicks.

    Parameters
    ----------
    matrix : ndarray (n, n), symmetric distances between the route's entries (by index).
    route : int array (n,), a permutation of 0..n-1 with its ends fixed.
    rng : numpy Generator for the kicks.
    max_kicks, stall_kicks : at most ``max_kicks`` kicks; stop after ``stall_kicks`` in a row
        that found nothing shorter.
    exact_inner : routes with at most this many inner entries are solved exactly (Held-Karp,
        O(2^m m^2)); 0 always searches.

    Returns
    -------
    (route, kicks): the best route found and the number of kicks made (0 when solved exactly).
    """
    matrix = np.ascontiguousarray(matrix, dtype=float)
    route = np.ascontiguousarray(route, dtype=np.int64).copy()
    if len(route) <= 4 or len(route) - 2 <= exact_inner:
        return (_held_karp(matrix, route) if len(route) > 3 else route), 0
    neigh = neighbour_lists(matrix)
    draws = rng.random((max(0, int(max_kicks)), 3))
    best, kicks = _search(matrix, route, neigh, draws, int(stall_kicks))
    return best, int(kicks)
