//! Multi-robot solutions, their lacam3/pibt2 text format, and the lacam3 metrics.
