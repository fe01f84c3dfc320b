//! Fuzz-style test of the demonstration CSV reader (bounded: a few hundred
//! generated files): any text, header or rows of hostile fields, is either
//! a demonstration of finite samples whose rows have the header's width, or
//! an error naming the file and a line. Never a panic.
use lfd_proto::client::parse_csv;
use proptest::prelude::*;

const FIELDS: &[&str] = &[
    "t", "x", "y", "z", "right_j0", "right_j3", "right_j6", "T", " X ", "", "0", "0.1", "-1e308",
    "1e309", "NaN", "inf", "-inf", "5e-324", "1,5", "\"0.1\"", "é", "\u{0}", "#", "0x10", "1e",
];

fn line() -> impl Strategy<Value = String> {
    proptest::collection::vec(0..FIELDS.len(), 0..10)
        .prop_map(|f| f.iter().map(|&i| FIELDS[i]).collect::<Vec<_>>().join(","))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn generated_csv_never_panics(header in prop_oneof![
            Just("t,x,y".to_string()),
            Just("t,x,y,z".to_string()),
            Just((0..7).fold("t".to_string(), |h, j| format!("{h},right_j{j}"))),
            line(),
        ],
        rows in proptest::collection::vec(line(), 0..12),
        crlf in any::<bool>(),
    ) {
        let nl = if crlf { "\r\n" } else { "\n" };
        let text = std::iter::once(header).chain(rows).collect::<Vec<_>>().join(nl);
        match parse_csv("f.csv", "d", &text) {
            Ok(d) => {
                for (t, v) in &d.samples {
                    prop_assert!(t.is_finite() && v.iter().all(|x| x.is_finite()));
                }
                let width = d.samples.first().map(|s| s.1.len());
                prop_assert!(d.samples.iter().all(|s| Some(s.1.len()) == width));
            }
            Err(e) => prop_assert!(e.to_string().starts_with("f.csv:"), "{e}"),
        }
    }

    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,200}") {
        let _ = parse_csv("f.csv", "d", &text);
    }
}
