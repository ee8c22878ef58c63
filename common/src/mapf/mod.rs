//! Window encoding: time-expanded, BFS-pruned binary variables and penalties of one planning window.
