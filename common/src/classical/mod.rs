//! Classical MAPF planners: space-time A*, prioritised planning and conflict-based search.
