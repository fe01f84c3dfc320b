//! Fuzz-style tests of the scenario parser (bounded: a few hundred mutated
//! files, well under a second each run): mutated scenario text — hostile
//! numbers (NaN spelled out, ±1e308, subnormals, huge counts), structural
//! edits and truncations — is parsed without a panic; a file that parses
//! also answers every query of the format without one.
use lfd_scenario::Scenario;
use proptest::prelude::*;

/// A small scenario using every part of the format (all shapes, a motion).
const BASE: &str = r#"{"name": "f", "dimension": 2,
 "demonstrations": [{"id": "d0", "samples": [[0, 0, 0], [0.1, 0.01, 0.02], [0.2, 0.02, 0.05], [0.3, 0.03, 0.09], [0.4, 0.05, 0.1]]},
                    {"samples": [[0, 0, 0.001], [0.1, 0.012, 0.02], [0.2, 0.021, 0.05], [0.3, 0.031, 0.09], [0.45, 0.05, 0.1]]}],
 "train": {"components": 2, "seed": 3},
 "start": [0, 0], "goal": [0.05, 0.1], "tool_radius": 0.004, "margin": 0.001, "steps": 20, "confidence": 2,
 "obstacles": [
  {"id": "o1", "sphere": {"center": [0.02, 0.05], "radius": 0.01}},
  {"id": "o2", "box": {"center": [0.03, 0.02], "half_extents": [0.01, 0.01], "yaw": 0.3}},
  {"id": "o3", "capsule": {"a": [0.0, 0.1], "b": [0.01, 0.1], "radius": 0.005}},
  {"id": "o4", "convex_hull": {"points": [[0.1, 0.1], [0.11, 0.1], [0.1, 0.11]]}},
  {"id": "m", "sphere": {"center": [0.1, 0.0], "radius": 0.01}, "motion": [[0, 0, 0], [1, 0.01, 0.0]]}]}"#;

const TOKENS: &[&str] = &[
    "1e308",
    "-1e308",
    "1e309",
    "NaN",
    "Infinity",
    "-0",
    "5e-324",
    "0",
    "-1",
    "1e20",
    "4294967297",
    "18446744073709551616",
    "[]",
    "{}",
    "null",
    "true",
    "\"x\"",
    "[[]]",
    "[0.1, 0.1]",
    "[0.1, 0.1, 0.1]",
    "[[0.1, 0.1], [0.1, 0.1], [0.1, 0.1]]",
    ",",
    "]",
    "}",
    "\"\u{0}\"",
    "\"é\"",
];

/// Byte offsets of the starts and ends of number literals in `text`.
fn numbers(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut out = vec![];
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'-' || b[i].is_ascii_digit() {
            let s = i;
            i += 1;
            while i < b.len()
                && (b[i].is_ascii_digit() || matches!(b[i], b'.' | b'e' | b'E' | b'-' | b'+'))
            {
                i += 1;
            }
            out.push((s, i));
        } else {
            i += 1;
        }
    }
    out
}

/// Everything a parsed scenario offers, exercised.
fn exercise(s: &Scenario) {
    let _ = s.demonstrations();
    let _ = s.train_config();
    let end = s.motion_end();
    for t in [0.0, 0.5, end, end + 1.0, -1.0] {
        let _ = s.obstacles_at(t);
        let _ = s.velocities_at(t);
    }
    let _ = s.is_moving();
    let _ = s.demonstrated_peak_speed();
    let _ = s.demonstrated_duration();
}

#[test]
fn the_base_file_parses() {
    let s = Scenario::parse("base.json", BASE).expect("base scenario parses");
    exercise(&s);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Number literals replaced by hostile tokens.
    #[test]
    fn hostile_numbers_never_panic(picks in proptest::collection::vec((any::<prop::sample::Index>(), 0..TOKENS.len()), 1..6)) {
        let spans = numbers(BASE);
        let mut chosen: Vec<(usize, usize, &str)> = picks
            .iter()
            .map(|(i, t)| {
                let (a, b) = spans[i.index(spans.len())];
                (a, b, TOKENS[*t])
            })
            .collect();
        chosen.sort_by_key(|c| std::cmp::Reverse(c.0));
        chosen.dedup_by_key(|c| c.0);
        let mut text = BASE.to_string();
        for (a, b, tok) in chosen {
            text.replace_range(a..b, tok);
        }
        if let Ok(s) = Scenario::parse("f.json", &text) {
            exercise(&s);
        }
    }

    /// Arbitrary splices and truncations of the text.
    #[test]
    fn structural_edits_never_panic(at in any::<prop::sample::Index>(), len in 0usize..40, tok in 0..TOKENS.len(), cut in any::<bool>()) {
        let mut text = BASE.to_string();
        let mut a = at.index(text.len());
        while !text.is_char_boundary(a) { a -= 1; }
        if cut {
            text.truncate(a);
        } else {
            let mut b = (a + len).min(text.len());
            while !text.is_char_boundary(b) { b -= 1; }
            text.replace_range(a..b, TOKENS[tok]);
        }
        if let Ok(s) = Scenario::parse("f.json", &text) {
            exercise(&s);
        }
    }
}
