"""The order of a system's components along direct-feedthrough connections, and its algebraic loops.

Component a must come before b at a communication point when an output of a
that depends directly on a's inputs (its model description's
``dependencies``) feeds an input of b without a delay: b needs the value
that a gives once its own inputs are set. Outputs that depend on no input
(a plant's angles) impose no order. A cycle of such connections is an
algebraic loop: no order can give every component its inputs first.
"""


def order(names, edges):
    """A topological order of ``names`` along ``edges``, ties broken by name; and the cycles left.

    Parameters
    ----------
    names : iterable of str
        The components.
    edges : iterable of (str, str)
        ``(a, b)``: a must come before b.

    Returns
    -------
    order : list of str
        Every name once: a topological order where one exists (Kahn's algorithm, the
        alphabetically first ready name next, so the order the user wrote does not matter);
        the names on cycles follow, alphabetically.
    cycles : list of list of str
        One cycle ``[a, b, ..., a]`` for each strongly connected group of names with a cycle.
    """
    names = sorted(set(names))
    after = {n: set() for n in names}
    for a, b in edges:
        after[a].add(b)
    indegree = {n: 0 for n in names}
    for a in names:
        for b in after[a]:
            indegree[b] += 1
    ready = sorted(n for n in names if indegree[n] == 0)
    out = []
    while ready:
        n = ready.pop(0)
        out.append(n)
        for b in sorted(after[n]):
            indegree[b] -= 1
            if indegree[b] == 0:
                ready.append(b)
                ready.sort()
    left = [n for n in names if n not in out]
    return out + left, _cycles(left, after)


def _reach(start, after, within):
    """The names reachable from ``start`` in one or more steps, staying ``within``."""
    seen, todo = set(), [start]
    while todo:
        for b in after[todo.pop()]:
            if b in within and b not in seen:
                seen.add(b)
                todo.append(b)
    return seen


def _path(start, goal, after, within):
    """A shortest path start -> ... -> goal (breadth first, successors by name)."""
    came, todo = {start: None}, [start]
    while todo:
        node = todo.pop(0)
        for b in sorted(after[node]):
            if b not in within:
                continue
            if b == goal:
                path = [node]
                while came[path[-1]] is not None:
                    path.append(came[path[-1]])
                return path[::-1] + [goal]
            if b not in came:
                came[b] = node
                todo.append(b)
    return None


def _cycles(left, after):
    """One cycle through each strongly connected group of ``left`` that has one (small graphs: no Tarjan)."""
    left = set(left)
    cycles, done = [], set()
    for start in sorted(left):
        if start in done:
            continue
        reach = _reach(start, after, left)
        group = {n for n in reach if start in _reach(n, after, left)} | {start}
        done |= group
        if start in reach:  # start lies on a cycle
            cycles.append(_path(start, start, after, left))
    return cycles
