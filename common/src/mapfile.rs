//! Loading grid maps: MovingAI `.map` files and inline ASCII rows from scenario files.
//!
//! A MovingAI map starts with a header (`type octile`, `height H`, `width W`, `map`; the height
//! and width lines may come in either order), then `H` rows of `W` characters. `.` and `G` are
//! free; `@`, `O`, `T`, `S` and `W` are blocked. Any other character is an error naming its line
//! and column. Inline rows in a scenario use the same characters.

use crate::error::{InputError, Location, display, read_text};
use crate::grid::Grid;
use std::path::Path;

/// Whether a map character is free (`Some(true)`), blocked (`Some(false)`) or unknown (`None`).
pub fn cell_char(ch: char) -> Option<bool> {
    match ch {
        '.' | 'G' => Some(true),
        '@' | 'O' | 'T' | 'S' | 'W' => Some(false),
        _ => None,
    }
}

/// Load a MovingAI `.map` file.
pub fn load_map(path: &Path) -> Result<Grid, InputError> {
    let text = read_text(path)?;
    parse_map(&text, &display(path))
}

/// Parse the text of a MovingAI `.map` file; `file` names it in error messages.
pub fn parse_map(text: &str, file: &str) -> Result<Grid, InputError> {
    let lines: Vec<&str> = text.lines().map(|l| l.trim_end_matches('\r')).collect();
    let header = parse_header(&lines, file)?;
    let body = &lines[header.rows_from..];
    // Trailing blank lines are harmless; anything else past the last row is an error below.
    let used = body.iter().rposition(|l| !l.trim().is_empty()).map_or(0, |i| i + 1);
    if used != header.height {
        let line = header.rows_from + used.min(header.height) + 1;
        return Err(InputError::RowCount {
            at: Location::line(file, line),
            found: used,
            expected: header.height,
        });
    }
    let rows: Vec<&str> = body[..used].to_vec();
    grid_from_rows(&rows, Some(header.width), |row| Location::line(file, header.rows_from + row + 1))
}

/// Build a grid from ASCII rows (all of one width). `width` is the expected width when a
/// header gave one; `locate(row)` says where row `row` (0-based) came from, for error messages.
pub fn grid_from_rows(
    rows: &[&str],
    width: Option<usize>,
    locate: impl Fn(usize) -> Location,
) -> Result<Grid, InputError> {
    let Some(first) = rows.first() else {
        return Err(InputError::RowCount { at: locate(0), found: 0, expected: 1 });
    };
    let width = width.unwrap_or_else(|| first.chars().count());
    if width == 0 {
        return Err(InputError::RowWidth { at: locate(0), found: 0, expected: 1 });
    }
    // Sized from the text, not the header, so a lying header cannot ask for a huge buffer.
    let mut free = Vec::with_capacity(first.len().saturating_mul(rows.len()));
    for (y, row) in rows.iter().enumerate() {
        let found = row.chars().count();
        if found != width {
            return Err(InputError::RowWidth { at: locate(y), found, expected: width });
        }
        for (x, ch) in row.chars().enumerate() {
            let cell =
                cell_char(ch).ok_or_else(|| InputError::MapChar { at: locate(y).with_column(x + 1), ch })?;
            free.push(cell);
        }
    }
    let (w, h) = (to_u32(width, &locate)?, to_u32(rows.len(), &locate)?);
    Ok(Grid::from_free(w, h, free))
}

fn to_u32(n: usize, locate: &impl Fn(usize) -> Location) -> Result<u32, InputError> {
    u32::try_from(n).map_err(|_| InputError::MapHeader {
        at: locate(0),
        message: format!("map dimension {n} is too large"),
    })
}

/// The map as a MovingAI `.map` text (free `.`, blocked `@`).
pub fn to_movingai(grid: &Grid) -> String {
    let mut out = format!("type octile\nheight {}\nwidth {}\nmap\n", grid.height(), grid.width());
    for row in grid.to_rows() {
        out.push_str(&row);
        out.push('\n');
    }
    out
}

struct Header {
    width: usize,
    height: usize,
    /// Index (0-based) of the first map row in the file's lines.
    rows_from: usize,
}

fn parse_header(lines: &[&str], file: &str) -> Result<Header, InputError> {
    let bad =
        |line: usize, message: String| InputError::MapHeader { at: Location::line(file, line + 1), message };
    let first = lines.first().copied().unwrap_or("");
    match first.split_whitespace().collect::<Vec<_>>().as_slice() {
        ["type", _] => {}
        _ => return Err(bad(0, format!("expected `type octile` on the first line, found {first:?}"))),
    }
    let (mut width, mut height) = (None, None);
    for (i, line) in lines.iter().enumerate().skip(1) {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["map"] => {
                let width =
                    width.ok_or_else(|| bad(i, "the header has no `width W` line before `map`".into()))?;
                let height =
                    height.ok_or_else(|| bad(i, "the header has no `height H` line before `map`".into()))?;
                return Ok(Header { width, height, rows_from: i + 1 });
            }
            ["height", n] => height = Some(parse_dimension(n, i, "height", &bad)?),
            ["width", n] => width = Some(parse_dimension(n, i, "width", &bad)?),
            _ => return Err(bad(i, format!("expected `height H`, `width W` or `map`, found {line:?}"))),
        }
    }
    Err(bad(lines.len().saturating_sub(1), "the header never ends with a `map` line".into()))
}

fn parse_dimension(
    text: &str,
    line: usize,
    key: &str,
    bad: &impl Fn(usize, String) -> InputError,
) -> Result<usize, InputError> {
    match text.parse::<usize>() {
        Ok(n) if n > 0 && n <= u32::MAX as usize => Ok(n),
        _ => Err(bad(line, format!("`{key}` must be a positive integer, found {text:?}"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::Pos;

    #[test]
    fn parses_a_small_map() {
        let g = parse_map("type octile\nheight 2\nwidth 3\nmap\n.@G\nTO.\n", "m.map").unwrap();
        assert_eq!((g.width(), g.height()), (3, 2));
        assert!(g.is_free(Pos::new(0, 0)) && !g.is_free(Pos::new(1, 0)) && g.is_free(Pos::new(2, 0)));
        assert!(!g.is_free(Pos::new(0, 1)) && !g.is_free(Pos::new(1, 1)) && g.is_free(Pos::new(2, 1)));
        assert_eq!(parse_map(&to_movingai(&g), "again").unwrap(), g);
    }

    #[test]
    fn reports_line_and_column_of_unknown_char() {
        let err = parse_map("type octile\nheight 2\nwidth 3\nmap\n...\n.x.\n", "m.map").unwrap_err();
        assert!(matches!(err, InputError::MapChar { ch: 'x', .. }), "{err}");
        assert_eq!(err.location().to_string(), "m.map:6:2");
    }
}
