//! Bounded fuzzing of every decoder that reads network or file input, in `cargo test`: a
//! seeded mutation run per target, proptest properties on structured and random inputs, and
//! one regression test per input that once crashed a decoder or made it allocate without
//! bound. The long runs use `examples/fuzz.rs` over the same targets.

#[allow(dead_code)]
mod fuzz_targets;

use fuzz_targets::{Limit, Verdict, execute, targets};
use proptest::prelude::*;

#[global_allocator]
static METER: fuzz_targets::meter::Meter = fuzz_targets::meter::Meter;

fn target(name: &str) -> targets::Target {
    targets::all().into_iter().find(|t| t.name == name).unwrap_or_else(|| panic!("no target {name}"))
}

/// Feed one input; fail the test on a panic or an allocation over the target's budget, and
/// return whether the decoder accepted it.
fn feed(name: &str, input: &[u8]) -> Result<(), String> {
    let t = target(name);
    let (verdict, usage) = execute(&t, input);
    let allowed = t.budget + 64 * input.len();
    assert!(
        usage.peak <= allowed && usage.huge == 0,
        "{name}: held {} bytes (allowed {allowed}) on {:?}",
        usage.peak,
        String::from_utf8_lossy(input)
    );
    match verdict {
        Verdict::Accepted => Ok(()),
        Verdict::Rejected(reason) => Err(reason),
        Verdict::Panicked(reason) => {
            panic!("{name} panicked: {reason} on {:?}", String::from_utf8_lossy(input))
        }
    }
}

#[test]
fn every_target_survives_a_bounded_mutation_run() {
    for t in targets::all() {
        let report = fuzz_targets::fuzz(&t, 7, Limit::Inputs(1500));
        for f in report.panics.iter().chain(&report.over_budget).take(3) {
            eprintln!("{}: {} on {:?}", t.name, f.reason, String::from_utf8_lossy(&f.input));
        }
        assert_eq!(
            report.failures(),
            0,
            "{}: {} panics, {} over budget",
            t.name,
            report.panics.len(),
            report.over_budget.len()
        );
        assert_eq!(report.inputs, 1500);
        // The run reached both sides of each decoder: something accepted, something rejected.
        assert!(
            report.accepted > 0 && report.rejected > 0,
            "{}: {} accepted, {} rejected",
            t.name,
            report.accepted,
            report.rejected
        );
    }
}

#[test]
fn every_seed_is_accepted() {
    for t in targets::all() {
        let seeds = (t.seeds)();
        assert!(!seeds.is_empty(), "{} has no seeds", t.name);
        for (i, seed) in seeds.iter().enumerate() {
            if let Err(reason) = feed(t.name, seed) {
                // Scenario seeds outside scenarios/ name maps relative to their own folder.
                assert!(
                    t.name == "scenario-toml" && reason.contains("cannot read"),
                    "{} seed {i}: {reason}",
                    t.name
                );
            }
        }
    }
}

fn arb_pos() -> impl Strategy<Value = [u32; 2]> {
    prop_oneof![[0u32..64, 0u32..64], [any::<u32>(), any::<u32>()]]
}

fn arb_state() -> impl Strategy<Value = qfleet_common::wire::StateMsg> {
    use qfleet_common::wire::{Mode, StateMsg, WIRE_VERSION};
    (any::<u32>(), any::<u64>(), arb_pos(), arb_pos(), 0..3usize, proptest::option::of(any::<u64>()))
        .prop_map(|(robot, tick, pos, goal, mode, plan_window)| StateMsg {
            v: WIRE_VERSION,
            robot,
            tick,
            pos,
            goal,
            mode: [Mode::Centralized, Mode::Fallback, Mode::Arrived][mode],
            plan_window,
            agent: String::new(),
            intent_start: None,
            errand: None,
            errand_done: None,
        })
}

fn arb_plan() -> impl Strategy<Value = qfleet_common::wire::PlanMsg> {
    use qfleet_common::wire::{PlanMsg, WIRE_VERSION};
    (any::<u32>(), any::<u64>(), any::<u64>(), any::<u64>(), proptest::collection::vec(arb_pos(), 0..40))
        .prop_map(|(robot, window, epoch, start_tick, path)| PlanMsg {
            v: WIRE_VERSION,
            robot,
            window,
            epoch,
            coordinator: String::new(),
            start_tick,
            path,
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// Structured: any state and plan survives both encodings, and every truncation and every
    /// one-byte change of its encoding is rejected or decodes, never panics.
    #[test]
    fn messages_round_trip_and_damaged_ones_fail_cleanly(state in arb_state(), plan in arb_plan(), at in any::<prop::sample::Index>(), byte in any::<u8>()) {
        use qfleet_common::wire::{Encoding, encode};
        for (enc, name) in [(Encoding::Bincode, "wire-bincode"), (Encoding::Json, "wire-json")] {
            for (kind, bytes) in [(0u8, encode(&state, enc)), (1u8, encode(&plan, enc))] {
                let input = [vec![kind], bytes].concat();
                prop_assert!(feed(name, &input).is_ok());
                let i = 1 + at.index(input.len() - 1);
                let _ = feed(name, &input[..i]);
                let mut changed = input.clone();
                changed[i] = byte;
                let _ = feed(name, &changed);
            }
        }
    }

    /// Unstructured: any bytes, for every target.
    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        for t in targets::all() {
            let _ = feed(t.name, &bytes);
        }
    }

    /// Text over each format's alphabet, which gets past the UTF-8 and header checks.
    #[test]
    fn format_alphabet_text_never_panics(text in "[0-9 .@\\n\\t#=,():a-z\\[\\]\"-]{0,400}") {
        for t in targets::all() {
            let _ = feed(t.name, text.as_bytes());
        }
    }

    /// Any grid written as a MovingAI map reads back the same.
    #[test]
    fn written_maps_read_back(w in 1usize..20, cells in proptest::collection::vec(any::<bool>(), 1..400)) {
        let h = cells.len().div_ceil(w);
        let rows: Vec<String> = (0..h).map(|y| (0..w).map(|x| if cells.get(y * w + x).copied().unwrap_or(true) { '.' } else { '@' }).collect()).collect();
        let text = format!("type octile\nheight {h}\nwidth {w}\nmap\n{}\n", rows.join("\n"));
        prop_assert!(feed("movingai-map", text.as_bytes()).is_ok());
    }

    /// Mutants of the seed corpus from a proptest-chosen seed.
    #[test]
    fn seeded_mutants_never_panic(seed in any::<u64>()) {
        for t in targets::all() {
            let seeds = (t.seeds)();
            let mut m = fuzz_targets::mutate::Mutator::new(seed, fuzz_targets::MAX_INPUT);
            let pick = (seed as usize) % seeds.len();
            let input = m.mutate(&seeds[pick], t.dict, &seeds[(pick + 1) % seeds.len()]);
            let _ = feed(t.name, &input);
        }
    }
}

// ---------------------------------------------------------------- regressions found by fuzzing

/// `[map] agents = N` sized a vector by N before looking at the `.scen` rows: a 10-digit count
/// asked for 512 GiB in one allocation and aborted the process.
#[test]
fn regression_huge_agent_count_is_an_error_not_an_abort() {
    let text = "[map]\nfile = \"../data/mapf/random-32-32-10.map\"\nscen = \"../data/mapf/random-32-32-10-random-1.scen\"\nagents = 68719476736\n";
    let reason = feed("scenario-toml", text.as_bytes()).unwrap_err();
    assert!(reason.contains("asked for 68719476736 agents"), "{reason}");
    let text = text.replace("68719476736", "18446744073709551615");
    assert!(feed("scenario-toml", text.as_bytes()).is_err());
}

/// `# variables=67108864` (the old limit) made a 21-byte COO file allocate 2 GiB; the limit
/// is now 4,194,304 variables and a declared count above it is refused.
#[test]
fn regression_coo_declared_count_is_bounded() {
    let reason = feed("coo", b"# variables=67108864\n").unwrap_err();
    assert!(reason.contains("up to 4194304"), "{reason}");
    let reason = feed("coo", b"67108864 67108864 1\n").unwrap_err();
    assert!(reason.contains("out of range"), "{reason}");
    assert!(feed("coo", b"# variables=4194304\n").is_ok());
}

/// Solution cells far outside the map made `Pos::manhattan` overflow in the checker (a panic
/// in debug builds; in release the wrapped sum called a jump across the `u32` range a step).
#[test]
fn regression_solution_with_cells_at_the_edge_of_u32() {
    let text = "agents=1\nstarts=(0,0),\ngoals=(4294967295,2),\nsolution=\n0:(0,0),\n1:(4294967295,2),\n";
    assert!(feed("solution", text.as_bytes()).is_ok());
    let solution = qfleet_common::solution::Solution::parse(text, "s.txt").unwrap();
    let grid = qfleet_common::Grid::open(4, 4);
    let report = qfleet_common::checker::check(&grid, &solution.starts, &solution.goals, &solution.paths);
    assert!(!report.feasible);
}

/// A JSON state without the optional `plan_window` decodes (as `null`), so its re-encoding
/// is longer than the input: a property the fuzz target once wrongly asserted for JSON.
#[test]
fn regression_json_state_without_optional_field() {
    let msg = br#"{"v":1,"robot":3,"tick":42,"pos":[1,2],"goal":[7,9],"mode":"centralized","paln_window":5}"#;
    assert!(feed("wire-json", &[[0u8].as_slice(), msg].concat()).is_ok());
}

/// An endless file (`/dev/zero` named as the map) stops at the input-file limit instead of
/// growing a string until memory runs out.
#[cfg(target_os = "linux")]
#[test]
fn endless_input_files_are_cut_at_the_limit() {
    let err = qfleet_common::mapfile::load_map(std::path::Path::new("/dev/zero")).unwrap_err();
    assert!(err.to_string().contains("larger than the 256 MiB limit"), "{err}");
}
