"""Benchmark of bxopt's IDAS simulation against peers at matched accuracy.

Run ``python -m studies.bench.bench`` (see ``bench.py`` for the flags).
"""
