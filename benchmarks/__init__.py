"""Benchmarks of pursuit-nlp (run with ``python -m benchmarks STUDY``)."""
