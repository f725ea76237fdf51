"""evade benchmarks: ``make bench`` (``python -m benchmarks [NAME ...]``)."""
