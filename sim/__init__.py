"""Synthetic Ensenso-like bins with ground truth (the optional ``sim`` extra).

Imports ``store`` and ``model``.
"""
