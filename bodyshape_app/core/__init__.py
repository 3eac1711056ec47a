"""Shared ground: the error type, units, the measurement vocabulary, hardened readers, change signals, atomic writes, where assets live."""
