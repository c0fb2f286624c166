"""Compiled numeric core (numba): pure functions over plain arrays.

Nothing here knows about parameter objects, files or the CLI; the layers
above call in, never the other way round. Importing this package compiles
or loads the cached kernels, so the rest of flocknav imports it lazily.
"""
