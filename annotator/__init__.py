"""The human workflow (queues, sessions, retraining, reports, exports); no UI code.

Imports ``store`` and ``model``.
"""
