"""The pieces of scripts/soak.py: its processes, observer, faults, run loop, checks and report."""
