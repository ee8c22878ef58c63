//! Fuzzing of the decoders that read network or file input, on stable Rust: the targets
//! ([`targets`]), a seeded mutator ([`mutate`]), an allocation meter ([`meter`]) and the loop
//! here that feeds a target for a number of inputs or a time, catching panics and counting
//! inputs, acceptances, rejections (by kind of error), panics and over-budget allocations.
//!
//! Shared by the bounded run in `cargo test` (`tests/decoders_fuzz.rs`) and the time-boxed
//! driver (`examples/fuzz.rs`).

pub mod meter;
pub mod mutate;
pub mod targets;

use std::cell::{Cell, RefCell};
use std::collections::HashSet;
use std::panic::{self, AssertUnwindSafe};
use std::sync::Once;
use std::time::{Duration, Instant};
use targets::Target;

/// Mutants are cut to this many bytes (the largest seed, den520d.map, is about 66 KB).
pub const MAX_INPUT: usize = 128 * 1024;

/// How long or how much to fuzz one target.
#[derive(Clone, Copy, Debug)]
pub enum Limit {
    Inputs(u64),
    Time(Duration),
}

/// A failing input and why it failed.
#[derive(Clone, Debug)]
pub struct Failure {
    pub input: Vec<u8>,
    pub reason: String,
}

/// What one run of one target saw.
#[derive(Clone, Debug, Default)]
pub struct Report {
    pub target: &'static str,
    pub seed: u64,
    pub inputs: u64,
    pub accepted: u64,
    pub rejected: u64,
    /// Distinct kinds of rejection (the error message without its digits and quoted text).
    pub rejection_kinds: usize,
    pub panics: Vec<Failure>,
    pub over_budget: Vec<Failure>,
    /// Largest peak of bytes held by one input.
    pub max_peak: usize,
    pub corpus: usize,
    pub elapsed: Duration,
}

impl Report {
    pub fn failures(&self) -> usize {
        self.panics.len() + self.over_budget.len()
    }
}

thread_local! {
    static QUIET: Cell<bool> = const { Cell::new(false) };
    static LAST_PANIC: RefCell<Option<String>> = const { RefCell::new(None) };
}

/// Install (once) a panic hook that records a panic raised while fuzzing instead of printing
/// it, and leaves every other panic to the previous hook.
fn install_hook() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let previous = panic::take_hook();
        panic::set_hook(Box::new(move |info| {
            if QUIET.with(Cell::get) {
                let message = info
                    .payload()
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| info.payload().downcast_ref::<String>().cloned())
                    .unwrap_or_default();
                let at =
                    info.location().map(|l| format!(" at {}:{}", l.file(), l.line())).unwrap_or_default();
                LAST_PANIC.with(|p| *p.borrow_mut() = Some(format!("{message}{at}")));
            } else {
                previous(info);
            }
        }));
    });
}

/// What happened to one input.
pub enum Verdict {
    Accepted,
    Rejected(String),
    Panicked(String),
}

/// Feed one input to a target, catching a panic.
pub fn execute(target: &Target, input: &[u8]) -> (Verdict, meter::Usage) {
    install_hook();
    QUIET.with(|q| q.set(true));
    let (result, usage) =
        meter::measure(target.name, input, || panic::catch_unwind(AssertUnwindSafe(|| (target.run)(input))));
    QUIET.with(|q| q.set(false));
    let verdict = match result {
        Ok(Ok(())) => Verdict::Accepted,
        Ok(Err(reason)) => Verdict::Rejected(reason),
        Err(_) => Verdict::Panicked(LAST_PANIC.with(|p| p.borrow_mut().take()).unwrap_or_default()),
    };
    (verdict, usage)
}

/// The kind of a rejection: the first eight words of its message that hold no digit, quote or
/// other non-letter (so positions, values and quoted input do not make new kinds).
fn kind_of(reason: &str) -> String {
    let mut unquoted = String::new();
    let (mut quote, mut escaped): (Option<char>, bool) = (None, false);
    for ch in reason.chars() {
        match (quote, ch) {
            _ if escaped => escaped = false,
            (Some('"'), '\\') => escaped = true,
            (Some(q), c) if c == q => quote = None,
            (Some(_), _) => {}
            (None, '"' | '`') => quote = Some(ch),
            (None, c) => unquoted.push(c),
        }
    }
    let words: Vec<&str> = unquoted
        .split_whitespace()
        .filter(|w| w.chars().all(|c| c.is_ascii_alphabetic() || "(),:-.".contains(c)))
        .take(8)
        .collect();
    words.join(" ")
}

/// Fuzz `target` from `seed` until `limit`: first every seed input as is, then (one in ten)
/// generated inputs and (the rest) mutants of the corpus. An input joins the corpus when it
/// was accepted for the first few times or was rejected in a way not seen before.
pub fn fuzz(target: &Target, seed: u64, limit: Limit) -> Report {
    let start = Instant::now();
    let mut m = mutate::Mutator::new(seed, MAX_INPUT);
    let mut corpus: Vec<Vec<u8>> = (target.seeds)();
    let mut queue: Vec<Vec<u8>> = corpus.clone();
    queue.reverse();
    let mut kinds: HashSet<String> = HashSet::new();
    let mut report = Report { target: target.name, seed, ..Report::default() };
    let done = |report: &Report| match limit {
        Limit::Inputs(n) => report.inputs >= n,
        // Checking the clock every input costs little next to a decode.
        Limit::Time(t) => start.elapsed() >= t,
    };
    while !done(&report) {
        use rand::Rng;
        let input = match queue.pop() {
            Some(input) => input,
            None if corpus.is_empty() || m.rng().random_ratio(1, 10) => (target.generate)(m.rng()),
            None => {
                let a = m.rng().random_range(0..corpus.len());
                let b = m.rng().random_range(0..corpus.len());
                let (x, y) = (corpus[a].clone(), corpus[b].clone());
                m.mutate(&x, target.dict, &y)
            }
        };
        let (verdict, usage) = execute(target, &input);
        report.inputs += 1;
        report.max_peak = report.max_peak.max(usage.peak);
        let allowed = target.budget + 64 * input.len();
        if usage.peak > allowed || usage.huge > 0 {
            let reason = format!(
                "held {} bytes at peak (allowed {allowed}), largest huge request {}",
                usage.peak, usage.huge
            );
            report.over_budget.push(Failure { input: input.clone(), reason });
        }
        let keep = match verdict {
            Verdict::Accepted => {
                report.accepted += 1;
                report.accepted <= 64 || m.rng().random_ratio(1, 64)
            }
            Verdict::Rejected(reason) => {
                report.rejected += 1;
                kinds.insert(kind_of(&reason))
            }
            Verdict::Panicked(reason) => {
                report.panics.push(Failure { input: input.clone(), reason });
                false
            }
        };
        if keep {
            if corpus.len() < 4096 {
                corpus.push(input);
            } else {
                let i = m.rng().random_range(0..corpus.len());
                corpus[i] = input;
            }
        }
    }
    report.rejection_kinds = kinds.len();
    report.corpus = corpus.len();
    report.elapsed = start.elapsed();
    report
}
