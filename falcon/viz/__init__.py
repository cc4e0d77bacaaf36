"""Visualisation: the rerun debug stream and PNG helpers."""
