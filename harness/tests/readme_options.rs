//! The option table of `docs/cli.md` says what `--help` says: every option it lists is an option
//! of every command it names (`all` naming every subcommand), a default that `--help` prints is
//! the one the table gives, and the window planner's defaults are `PlannerConfig::default()`'s.

use qfleet_common::planner::PlannerConfig;
use qfleet_harness::process::Binaries;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

struct Row {
    flags: Vec<String>,
    commands: Vec<String>,
    default: String,
}

/// Every subcommand of the three binaries, as the table names them; `all` stands for these.
const COMMANDS: &[&str] = &[
    "plan",
    "validate",
    "serve",
    "qubo solve",
    "qubo energy",
    "qubo spy",
    "qubo random",
    "agent",
    "run",
    "study",
    "simulate",
    "credentials",
];

fn reference() -> String {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../docs/cli.md");
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The rows between the `options-table` markers.
fn rows(text: &str) -> Vec<Row> {
    let start = text.find("<!-- options-table -->").expect("docs/cli.md has the options table");
    let end = text.find("<!-- /options-table -->").expect("the table ends");
    text[start..end]
        .lines()
        .filter(|l| l.starts_with("| `"))
        .map(|line| {
            let cells: Vec<&str> = line.trim_matches('|').split(" | ").map(str::trim).collect();
            assert_eq!(cells.len(), 4, "a row has option, commands, meaning, default: {line}");
            let flags = cells[0].split(", ").map(|f| f.trim_matches('`').to_string()).collect();
            let commands: Vec<String> = cells[1]
                .split(", ")
                .map(|c| c.split(" (").next().unwrap_or(c).trim())
                .flat_map(|c| if c == "all" { COMMANDS.to_vec() } else { vec![c] })
                .map(str::to_string)
                .collect();
            assert!(!commands.is_empty(), "a row names the commands that take the option: {line}");
            Row { flags, commands, default: cells[3].to_string() }
        })
        .collect()
}

/// `--help` of a command named in the table.
fn help(command: &str, bins: &Binaries) -> String {
    let scenario = Path::new(env!("CARGO_BIN_EXE_qfleet-scenario"));
    let (program, args): (&Path, Vec<&str>) = match command {
        "plan" | "validate" | "serve" => (&bins.coordinator, vec![command]),
        "qubo solve" | "qubo energy" | "qubo spy" | "qubo random" => {
            (&bins.coordinator, command.split(' ').collect())
        }
        "agent" => (&bins.agent, vec![]),
        "run" | "study" | "simulate" | "credentials" => (scenario, vec![command]),
        other => panic!("the table names an unknown command `{other}`"),
    };
    let out = Command::new(program).args(&args).arg("--help").output().expect("--help runs");
    assert!(out.status.success(), "{command} --help failed");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The help paragraph of `flag`: its line and the indented lines after it.
fn paragraph<'a>(help: &'a str, flag: &str) -> Option<String> {
    let lines: Vec<&'a str> = help.lines().collect();
    let at = lines.iter().position(|l| {
        let t = l.trim_start();
        t.starts_with(&format!("{flag} "))
            || t == flag
            || t.starts_with(&format!("{flag}="))
            || t.contains(&format!(", {flag} "))
            || t.ends_with(&format!(", {flag}"))
    })?;
    let mut text = lines[at].to_string();
    for l in &lines[at + 1..] {
        if l.trim_start().starts_with('-') || l.trim().is_empty() && text.contains("[default") {
            break;
        }
        text.push(' ');
        text.push_str(l.trim());
    }
    Some(text)
}

#[test]
fn every_listed_option_exists_with_the_default_the_table_gives() {
    let bins = Binaries::locate_once().expect("fleet binaries");
    let text = reference();
    let rows = rows(&text);
    assert!(rows.len() >= 15, "the table lists the options");
    for command in COMMANDS {
        assert!(
            rows.iter().any(|r| r.commands.iter().any(|c| c == command)),
            "the table names no option of `{command}`"
        );
    }
    let mut helps: HashMap<&str, String> = HashMap::new();
    for row in &rows {
        for command in &row.commands {
            let help = helps.entry(command.as_str()).or_insert_with(|| help(command, &bins));
            for flag in &row.flags {
                let para = paragraph(help, flag).unwrap_or_else(|| {
                    panic!("docs/cli.md lists {flag} for `{command}`, --help does not:\n{help}")
                });
                if let Some(at) = para.find("[default: ") {
                    let value = para[at + 10..].split(']').next().unwrap_or("");
                    assert!(
                        row.default.contains(value),
                        "{command} {flag}: --help says default {value}, docs/cli.md says {}",
                        row.default
                    );
                }
            }
        }
    }
}

#[test]
fn the_window_defaults_in_the_table_are_the_planners() {
    let d = PlannerConfig::default();
    let rows = rows(&reference());
    let default_of = |flag: &str| {
        rows.iter().find(|r| r.flags.iter().any(|f| f == flag)).map(|r| r.default.clone()).expect(flag)
    };
    assert_eq!(default_of("--window"), format!("{}, {}, {}", d.window, d.commit, d.slack));
    assert_eq!(default_of("--reads"), format!("{}, {}", d.reads, d.sweeps));
    assert_eq!(default_of("--seed"), d.seed.to_string());
}
