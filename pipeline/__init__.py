"""foamt1 pipeline: experiment video (or frames, or CSV) -> l1(t) -> fit -> reports."""

__version__ = "0.1.0"
