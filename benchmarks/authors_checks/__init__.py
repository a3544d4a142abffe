"""Checks of this code against the authors' (github.com/sztaki-hu/hier), and the tools that set up and run the
authors' code beside ours (setup.sh, config.py, export.py: they import nothing of the project and run by path).
The checks run from the repository root as modules, e.g. ``python -m benchmarks.authors_checks.replay_ours
authors.pkl``. Their outputs, and the notes on them, are under benchmarks/results/authors-checks/ and in
docs/fidelity.md.
"""
