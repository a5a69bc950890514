"""One reader module per scene format; :mod:`store.read` picks one by path and exposes them.

Each reader module has ``read(path: Path, options: ReadOptions) -> list[Scene]``.
"""
