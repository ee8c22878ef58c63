//! Errors for bad input: every variant names the file, line or field and what is wrong.
