"""The ground floor: what every layer may import, and which imports nothing of sigmascope's.

- ``names``: ``UnknownNameError``, the one error of every registry;
- ``extras``: which optional part (``pip install 'sigmascope[...]'``) provides which module;
- ``files``: writing a file whole or not at all, reading a file from someone else within bounds,
  the canonical JSON of a config;
- ``arrays``: which points of a long curve to keep;
- ``keys``: telling a JAX PRNG key from an array.
"""
