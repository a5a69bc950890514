"""What is read from or written to disk: scenes, camera models, the SQLite database.

Imports nothing from the other binpick layers.
"""
