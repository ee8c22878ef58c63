//! The qfleet scenario runner: spawns real coordinator and agent processes, injects faults,
//! records the trace and measures the run.
