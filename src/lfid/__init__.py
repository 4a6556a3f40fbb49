"""lfid: learning from intuition vs. learning from dynamics on PHYRE-B."""

__version__ = "0.1.0"
