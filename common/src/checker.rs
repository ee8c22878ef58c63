//! The solution checker: reports every violation of a multi-robot plan.
