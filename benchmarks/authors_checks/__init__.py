"""Checks of this code against the authors' (github.com/sztaki-hu/hier), run from the repository root as modules,
e.g. ``python -m benchmarks.authors_checks.replay_ours authors.pkl``. Their outputs, and the notes on them, are
under benchmarks/results/authors-checks/ and in docs/fidelity.md.
"""
