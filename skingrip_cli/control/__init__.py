"""The paper's controllers as plain functions over plain data (Section III-C/D, Algorithms 1-2)."""
