"""The version of jiwoa (a leaf: report files record it)."""

__version__ = "0.1.0"
