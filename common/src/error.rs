//! Errors for bad input: every variant names the file, line or field and what is wrong.
//!
//! All loaders (maps, `.scen` files, scenario TOML, solution files) report through
//! [`InputError`]. Each variant carries a [`Location`] (file, and where known the 1-based line,
//! column and the TOML field), so a message reads like
//! `scenarios/x.toml:12 (robots[1].goal): goal (9,9) is on an obstacle`. Binaries print the
//! message and exit with code 2; nothing here panics.

use crate::grid::Pos;
use std::fmt;
use std::path::Path;

/// Where in the input a problem was found. Lines and columns are 1-based.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Location {
    /// The file as the user named it (or a label such as `<inline>`).
    pub file: String,
    pub line: Option<usize>,
    pub column: Option<usize>,
    /// The scenario field, e.g. `robots[2].start` or `map.rows[3]`.
    pub field: Option<String>,
}

impl Location {
    /// A location naming only the file.
    pub fn file(file: impl Into<String>) -> Self {
        Location { file: file.into(), ..Default::default() }
    }

    /// A location naming a file and a 1-based line.
    pub fn line(file: impl Into<String>, line: usize) -> Self {
        Location { file: file.into(), line: Some(line), ..Default::default() }
    }

    /// This location with a 1-based column added.
    pub fn with_column(mut self, column: usize) -> Self {
        self.column = Some(column);
        self
    }

    /// This location with a scenario field name added.
    pub fn with_field(mut self, field: impl Into<String>) -> Self {
        self.field = Some(field.into());
        self
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
            if let Some(column) = self.column {
                write!(f, ":{column}")?;
            }
        }
        if let Some(field) = &self.field {
            write!(f, " ({field})")?;
        }
        Ok(())
    }
}

/// Everything that can be wrong with a map, scenario, `.scen` or solution file.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    #[error("{at}: cannot read the file: {source}; check the path")]
    Io {
        at: Location,
        #[source]
        source: std::io::Error,
    },
    #[error("{at}: bad map header: {message}")]
    MapHeader { at: Location, message: String },
    #[error("{at}: map row has {found} cells, expected {expected} (the map's width)")]
    RowWidth { at: Location, found: usize, expected: usize },
    #[error("{at}: map has {found} rows, expected {expected} (the map's height)")]
    RowCount { at: Location, found: usize, expected: usize },
    #[error(
        "{at}: unknown map character {ch:?}; use '.' or 'G' for free cells and '@', 'O', 'T', 'S' or 'W' for blocked ones"
    )]
    MapChar { at: Location, ch: char },
    #[error("{at}: {message}")]
    Toml { at: Location, message: String },
    #[error("{at}: {message}")]
    MapSection { at: Location, message: String },
    #[error("{at}: robot {robot}: {what} {pos} is outside the {width}x{height} map")]
    OutOfBounds { at: Location, robot: u32, what: &'static str, pos: Pos, width: u32, height: u32 },
    #[error("{at}: robot {robot}: {what} {pos} is on an obstacle")]
    OnObstacle { at: Location, robot: u32, what: &'static str, pos: Pos },
    #[error("{at}: robot {robot}: start_time {start_time} is later than the limit of {limit} ticks")]
    StartTooLate { at: Location, robot: u32, start_time: u64, limit: u64 },
    #[error("{at}: robot id {robot} is used twice; give every robot its own id")]
    DuplicateId { at: Location, robot: u32 },
    #[error("{at}: robots {other} and {robot} both {what} at {pos}; every robot needs its own {what} cell")]
    DuplicateCell { at: Location, robot: u32, other: u32, what: &'static str, pos: Pos },
    #[error("{at}: robot {robot}: goal {goal} cannot be reached from start {start} (walls separate them)")]
    Unreachable { at: Location, robot: u32, start: Pos, goal: Pos },
    #[error("{at}: the scenario has no robots; add at least one [[robots]] entry (or ask for N >= 1 agents)")]
    NoRobots { at: Location },
    #[error("{at}: bad .scen file: {message}")]
    Scen { at: Location, message: String },
    #[error(
        "{at}: .scen row is for a {found_width}x{found_height} map, but the map is {map_width}x{map_height}; use the matching map"
    )]
    ScenMapSize { at: Location, found_width: u32, found_height: u32, map_width: u32, map_height: u32 },
    #[error("{at}: asked for {requested} agents, but the file has only {available} usable rows")]
    TooFewAgents { at: Location, requested: usize, available: usize },
    #[error("{at}: bad solution file: {message}")]
    Solution { at: Location, message: String },
    #[error("{at}: {message}")]
    Setting { at: Location, message: String },
}

impl InputError {
    /// Where the problem is.
    pub fn location(&self) -> &Location {
        match self {
            InputError::Io { at, .. }
            | InputError::MapHeader { at, .. }
            | InputError::RowWidth { at, .. }
            | InputError::RowCount { at, .. }
            | InputError::MapChar { at, .. }
            | InputError::Toml { at, .. }
            | InputError::MapSection { at, .. }
            | InputError::OutOfBounds { at, .. }
            | InputError::OnObstacle { at, .. }
            | InputError::StartTooLate { at, .. }
            | InputError::DuplicateId { at, .. }
            | InputError::DuplicateCell { at, .. }
            | InputError::Unreachable { at, .. }
            | InputError::NoRobots { at }
            | InputError::Scen { at, .. }
            | InputError::ScenMapSize { at, .. }
            | InputError::TooFewAgents { at, .. }
            | InputError::Solution { at, .. }
            | InputError::Setting { at, .. } => at,
        }
    }
}

/// Largest input file read (256 MiB): far above any map, scenario, solution or QUBO qfleet
/// handles, and a bound on what a path such as `/dev/zero` can make a loader allocate.
pub const MAX_INPUT_FILE_BYTES: u64 = 256 << 20;

/// Read a whole text file, reporting a missing or unreadable file with its path.
pub fn read_text(path: &Path) -> Result<String, InputError> {
    read_limited(path).map_err(|source| InputError::Io { at: Location::file(display(path)), source })
}

/// Read a whole UTF-8 file of at most [`MAX_INPUT_FILE_BYTES`]; a longer one (or an endless
/// device) is an `InvalidData` error after reading one byte past the limit.
pub fn read_limited(path: &Path) -> std::io::Result<String> {
    use std::io::Read;
    let mut text = String::new();
    std::fs::File::open(path)?.take(MAX_INPUT_FILE_BYTES + 1).read_to_string(&mut text)?;
    if text.len() as u64 > MAX_INPUT_FILE_BYTES {
        let message =
            format!("the file is larger than the {} MiB limit for input files", MAX_INPUT_FILE_BYTES >> 20);
        return Err(std::io::Error::new(std::io::ErrorKind::InvalidData, message));
    }
    Ok(text)
}

/// A path as it appears in messages.
pub fn display(path: &Path) -> String {
    path.display().to_string()
}

/// 1-based line of a byte offset in `text` (for spans reported by the TOML parser).
pub fn line_of_offset(text: &str, offset: usize) -> usize {
    let end = offset.min(text.len());
    text.as_bytes()[..end].iter().filter(|b| **b == b'\n').count() + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn location_formats_file_line_column_field() {
        let at = Location::line("a.toml", 3).with_column(7).with_field("robots[0].start");
        assert_eq!(at.to_string(), "a.toml:3:7 (robots[0].start)");
        assert_eq!(Location::file("m.map").to_string(), "m.map");
    }

    #[test]
    fn offsets_map_to_lines() {
        let text = "a\nbc\nd";
        assert_eq!(line_of_offset(text, 0), 1);
        assert_eq!(line_of_offset(text, 2), 2);
        assert_eq!(line_of_offset(text, 5), 3);
        assert_eq!(line_of_offset(text, 99), 3);
    }
}
