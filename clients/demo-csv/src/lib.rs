//! Demonstration CSV files (docs/demonstrations.md): a header row, then one sample per
//! row. Task space: `t,x,y` or `t,x,y,z`; joint space (Sawyer):
//! `t,right_j0,…,right_j6`. Columns are matched by name, in any order.
//! Every error names the file, the line and (where it applies) the column.
use anyhow::{Result, bail};
use std::path::Path;

/// Joint names of the Sawyer arm, in the order the server expects them.
pub const SAWYER_JOINTS: [&str; 7] = [
    "right_j0", "right_j1", "right_j2", "right_j3", "right_j4", "right_j5", "right_j6",
];

/// Space of a demonstration file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Space {
    /// Positions, metres (2 or 3 numbers).
    Task,
    /// Joint angles, radians (`SAWYER_JOINTS` order).
    Joint,
}

/// One parsed demonstration file.
#[derive(Debug, Clone)]
pub struct DemoFile {
    /// Demonstration id (the file stem).
    pub id: String,
    /// Space of `values`.
    pub space: Space,
    /// Column names of `values` (x,y or x,y,z, or the joint names).
    pub columns: Vec<String>,
    /// Timestamps, seconds.
    pub times: Vec<f64>,
    /// One row of values per timestamp.
    pub values: Vec<Vec<f64>>,
}

/// Reads and parses one demonstration file.
pub fn read(path: &Path) -> Result<DemoFile> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow::anyhow!("{}: cannot read: {e}", path.display()))?;
    let id = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "demo".into());
    parse(&path.display().to_string(), &id, &text)
}

/// Parses CSV text; `file` is used in error messages.
pub fn parse(file: &str, id: &str, text: &str) -> Result<DemoFile> {
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(true)
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(text.as_bytes());
    let headers = rdr
        .headers()
        .map_err(|e| anyhow::anyhow!("{file}:1: cannot read the header row: {e}"))?
        .clone();
    let names: Vec<String> = headers.iter().map(|h| h.to_ascii_lowercase()).collect();
    if names.iter().all(|n| n.is_empty()) {
        bail!("{file}:1: empty header; expected t,x,y | t,x,y,z | t,right_j0,…,right_j6");
    }
    let find = |n: &str| names.iter().position(|h| h == n);
    for (i, n) in names.iter().enumerate() {
        if names[..i].contains(n) {
            bail!("{file}:1:{}: column '{n}' appears twice", i + 1);
        }
    }
    let Some(t_col) = find("t") else {
        bail!(
            "{file}:1: no 't' column in the header '{}'; expected t,x,y | t,x,y,z | t,right_j0,…,right_j6",
            names.join(",")
        );
    };
    let has_joint = names.iter().any(|n| n.starts_with("right_j"));
    let (space, wanted): (Space, Vec<&str>) = if has_joint {
        (Space::Joint, SAWYER_JOINTS.to_vec())
    } else if find("z").is_some() {
        (Space::Task, vec!["x", "y", "z"])
    } else {
        (Space::Task, vec!["x", "y"])
    };
    let mut cols = Vec::new();
    for w in &wanted {
        match find(w) {
            Some(c) => cols.push(c),
            None => bail!(
                "{file}:1: missing column '{w}' (header is '{}')",
                names.join(",")
            ),
        }
    }
    for (i, n) in names.iter().enumerate() {
        if i != t_col && !cols.contains(&i) {
            bail!(
                "{file}:1:{}: unknown column '{n}'; expected t,x,y | t,x,y,z | t,right_j0,…,right_j6",
                i + 1
            );
        }
    }
    let mut times = Vec::new();
    let mut values = Vec::new();
    for rec in rdr.records() {
        let rec = rec.map_err(|e| {
            let line = e.position().map(|p| p.line()).unwrap_or(0);
            anyhow::anyhow!("{file}:{line}: {e}")
        })?;
        let line = rec.position().map(|p| p.line()).unwrap_or(0);
        if rec.len() != names.len() {
            bail!(
                "{file}:{line}: {} fields, the header has {}",
                rec.len(),
                names.len()
            );
        }
        let num = |c: usize| -> Result<f64> {
            let s = &rec[c];
            let v: f64 = s.parse().map_err(|_| {
                anyhow::anyhow!(
                    "{file}:{line}:{}: '{s}' in column '{}' is not a number",
                    c + 1,
                    names[c]
                )
            })?;
            if !v.is_finite() {
                bail!(
                    "{file}:{line}:{}: '{s}' in column '{}' is not finite",
                    c + 1,
                    names[c]
                );
            }
            Ok(v)
        };
        let t = num(t_col)?;
        if let Some(&prev) = times.last()
            && t <= prev
        {
            bail!(
                "{file}:{line}:{}: t = {t} is not after the previous sample's t = {prev}; times must be strictly increasing",
                t_col + 1
            );
        }
        let row = cols.iter().map(|&c| num(c)).collect::<Result<Vec<_>>>()?;
        times.push(t);
        values.push(row);
    }
    if times.len() < 2 {
        bail!(
            "{file}: {} samples; a demonstration needs at least 2 (more is better)",
            times.len()
        );
    }
    Ok(DemoFile {
        id: id.to_string(),
        space,
        columns: wanted.iter().map(|s| s.to_string()).collect(),
        times,
        values,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_task_space_in_any_column_order() {
        let d = parse("a.csv", "a", "y,t,x\n1,0,2\n3,0.1,4\n").unwrap();
        assert_eq!(d.space, Space::Task);
        assert_eq!(d.times, vec![0.0, 0.1]);
        assert_eq!(d.values, vec![vec![2.0, 1.0], vec![4.0, 3.0]]);
    }

    #[test]
    fn parses_3d_and_joint_space() {
        let d = parse("a.csv", "a", "t,x,y,z\n0,1,2,3\n1,1,2,3\n").unwrap();
        assert_eq!(d.columns.len(), 3);
        let j = parse(
            "j.csv",
            "j",
            "t,right_j0,right_j1,right_j2,right_j3,right_j4,right_j5,right_j6\n0,0,0,0,0,0,0,0\n1,1,1,1,1,1,1,1\n",
        )
        .unwrap();
        assert_eq!(j.space, Space::Joint);
        assert_eq!(j.values[1].len(), 7);
    }

    #[test]
    fn bad_number_names_file_line_and_column() {
        let e = parse("demo.csv", "d", "t,x,y\n0,0,0\n0.1,abc,0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("demo.csv:3:2"), "{e}");
        assert!(e.contains("'x'"), "{e}");
    }

    #[test]
    fn non_increasing_time_and_unknown_column_are_errors() {
        let e = parse("d.csv", "d", "t,x,y\n0,0,0\n0,1,1\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("d.csv:3"), "{e}");
        let e = parse("d.csv", "d", "t,x,y,w\n0,0,0,0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown column 'w'"), "{e}");
        let e = parse("d.csv", "d", "t,x\n0,0\n").unwrap_err().to_string();
        assert!(e.contains("missing column 'y'"), "{e}");
        let e = parse("d.csv", "d", "t,x,y\n0,0\n").unwrap_err().to_string();
        assert!(e.contains("d.csv:2"), "{e}");
    }
}
