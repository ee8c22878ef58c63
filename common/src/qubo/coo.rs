//! dimod-compatible COO text files (`dimod.serialization.coo`) for QUBO models.
