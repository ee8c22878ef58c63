//! SVG drawings: maps with robot paths, and QUBO sparsity patterns.
