"""Output-port callbacks that do not keep their system alive.

pydrake keeps a Python LeafSystem's output-port calc callback in C++. A bound method (or a
lambda over self) kept there holds the Python system through a reference cycle that Python's
garbage collector cannot see (drake#22515, #24162), so every diagram built with such a system
stays in memory for the life of the process: a sweep's worker grew by some 50 MB an episode.
`weak(method)` hands Drake a function that holds its system only weakly; the diagram that owns
the system keeps it alive for as long as anything can call it.
"""

import weakref


def weak(method):
    """A function calling the bound `method` through a weak reference to its object."""
    ref = weakref.WeakMethod(method)

    def call(*args):
        bound = ref()
        assert bound is not None  # the diagram that owns the system keeps it alive
        return bound(*args)

    call.__name__ = getattr(method, "__name__", "call")
    return call
