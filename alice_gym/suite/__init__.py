"""The benchmark suite: the canonical grid, the evaluation protocol, scores, datasets, imitation.

Sits on the bodies (environments) and on ALICE's generating mechanisms.
"""
