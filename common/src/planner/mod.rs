//! The windowed multi-robot QUBO planner: decomposition, solving, decode and repair, receding horizon.
