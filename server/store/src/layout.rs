//! How both backends lay a revision out (schema version 2): one small row and
//! content-addressed blobs.
//!
//! - The **row** of a revision is its [`SkillSummary`] without the training
//!   report, plus the keys of two blobs: its demonstration set and its model
//!   (none when untrained). The report is in the model blob; a listing of
//!   revisions reads it from there, so rows stay a few hundred bytes.
//! - The **head** of a skill is the whole summary of its latest revision, the
//!   report included: listing skills and resolving names read heads only.
//! - A **blob** is stored once under the SHA-256 of its bytes and counts the
//!   revisions that reference it. Revisions that share their demonstrations
//!   (training, an alias change, a rollback, a description edit) share one
//!   blob; revisions that share a model (everything but a training) share its
//!   blob. Deleting a skill releases its references; a blob no revision
//!   references any more is removed in the same transaction.
//!
//! # Demonstration-set encoding
//!
//! Canonical, so that equal sets give equal bytes and so equal keys. All
//! integers and floats little-endian; floats are the exact IEEE-754 bits, so
//! every sample reads back bit for bit:
//!
//! ```text
//! "LFDD" 0x01                      magic and format version
//! u32 count                        demonstrations, in upload order
//! count × {
//!   u32 id_len, id (UTF-8)
//!   u8 joint_space (0 or 1), u8 dim (2 or 3), u32 n
//!   n × f64 times, n·dim × f64 positions (row-major)
//! }
//! ```
//!
//! Decoding re-validates every demonstration ([`Demonstration::from_flat`]).
//! Models are stored as the JSON of [`TrainedModel`] (a few kilobytes).
use lfd_learn::{Demonstration, TrainedModel};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::{SkillRecord, SkillSummary, StoreError, StoredDemonstration};

const MAGIC: &[u8; 5] = b"LFDD\x01";

/// One blob: its key (hex SHA-256 of `bytes`) and its bytes.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Blob {
    pub(crate) key: String,
    pub(crate) bytes: Vec<u8>,
}

impl Blob {
    fn of(bytes: Vec<u8>) -> Self {
        let digest = Sha256::digest(&bytes);
        let key = digest.iter().map(|b| format!("{b:02x}")).collect();
        Self { key, bytes }
    }
}

/// The stored row of a revision (its summary has no report).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct RevisionRow {
    /// Everything but the demonstrations and the model.
    #[serde(flatten)]
    pub(crate) summary: SkillSummary,
    /// Key of the demonstration-set blob.
    pub(crate) demonstrations_blob: String,
    /// Key of the model blob, when trained.
    pub(crate) model_blob: Option<String>,
}

impl RevisionRow {
    /// The blob keys this row references (demonstrations first).
    pub(crate) fn blob_keys(&self) -> impl Iterator<Item = &str> {
        std::iter::once(self.demonstrations_blob.as_str()).chain(self.model_blob.as_deref())
    }
}

/// Splits a record into its row and its blobs (demonstrations first, then the
/// model when there is one).
pub(crate) fn split(record: &SkillRecord) -> Result<(RevisionRow, Vec<Blob>), StoreError> {
    let demos = Blob::of(encode_demonstrations(&record.demonstrations)?);
    let model = match &record.model {
        Some(m) => Some(Blob::of(serde_json::to_vec(m).map_err(|e| {
            StoreError::Internal(format!("cannot encode the model of {}: {e}", record.id))
        })?)),
        None => None,
    };
    let row = RevisionRow {
        summary: SkillSummary {
            report: None,
            ..record.summary()
        },
        demonstrations_blob: demos.key.clone(),
        model_blob: model.as_ref().map(|m| m.key.clone()),
    };
    Ok((row, std::iter::once(demos).chain(model).collect()))
}

/// Puts a record back together from its row and the bytes of its blobs.
pub(crate) fn assemble(
    row: RevisionRow,
    demonstrations: &[u8],
    model: Option<&[u8]>,
) -> Result<SkillRecord, StoreError> {
    let demonstrations =
        decode_demonstrations(demonstrations).map_err(|e| corrupt(&row.demonstrations_blob, &e))?;
    let model: Option<TrainedModel> = match (model, &row.model_blob) {
        (Some(bytes), Some(key)) => {
            Some(serde_json::from_slice(bytes).map_err(|e| corrupt(key, &e.to_string()))?)
        }
        (None, None) => None,
        (None, Some(key)) => return Err(corrupt(key, "the blob is missing")),
        (Some(_), None) => {
            return Err(StoreError::Internal(format!(
                "store is inconsistent: revision {} of {} has model bytes but no model key",
                row.summary.revision, row.summary.id
            )));
        }
    };
    let s = row.summary;
    Ok(SkillRecord {
        id: s.id,
        revision: s.revision,
        etag: s.etag,
        create_time_ms: s.create_time_ms,
        update_time_ms: s.update_time_ms,
        description: s.description,
        dimension: s.dimension,
        robot: s.robot,
        demonstrations,
        model,
        train_seconds: s.train_seconds,
        aliases: s.aliases,
    })
}

/// The summary of a listed revision: its row, with the report taken from the
/// model blob's bytes (when trained).
pub(crate) fn listed(row: RevisionRow, model: Option<&[u8]>) -> Result<SkillSummary, StoreError> {
    let mut summary = row.summary;
    if let Some(key) = &row.model_blob {
        let bytes = model.ok_or_else(|| corrupt(key, "the blob is missing"))?;
        let m: TrainedModel =
            serde_json::from_slice(bytes).map_err(|e| corrupt(key, &e.to_string()))?;
        summary.report = Some(m.report);
    }
    Ok(summary)
}

fn corrupt(key: &str, problem: &str) -> StoreError {
    StoreError::Internal(format!("corrupt blob {key} in the store: {problem}"))
}

fn encode_demonstrations(demos: &[StoredDemonstration]) -> Result<Vec<u8>, StoreError> {
    let floats: usize = demos
        .iter()
        .map(|d| d.demo.times().len() + d.demo.positions().len())
        .sum();
    let mut out = Vec::with_capacity(MAGIC.len() + 4 + demos.len() * 16 + floats * 8);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&len32(demos.len(), "demonstrations")?.to_le_bytes());
    for d in demos {
        let id = d.demo.id().as_bytes();
        out.extend_from_slice(&len32(id.len(), "id bytes")?.to_le_bytes());
        out.extend_from_slice(id);
        out.push(u8::from(d.joint_space));
        out.push(d.demo.dim() as u8);
        out.extend_from_slice(&len32(d.demo.len(), "samples")?.to_le_bytes());
        for v in d.demo.times().iter().chain(d.demo.positions()) {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    Ok(out)
}

fn len32(n: usize, what: &str) -> Result<u32, StoreError> {
    u32::try_from(n)
        .map_err(|_| StoreError::InvalidArgument(format!("{n} {what} do not fit the store format")))
}

/// A cursor over blob bytes.
struct Reader<'a>(&'a [u8]);

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        if self.0.len() < n {
            return Err(format!(
                "truncated: {n} more bytes expected, {} left",
                self.0.len()
            ));
        }
        let (head, rest) = self.0.split_at(n);
        self.0 = rest;
        Ok(head)
    }
    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }
    fn u32(&mut self) -> Result<usize, String> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    }
    fn f64s(&mut self, n: usize) -> Result<Vec<f64>, String> {
        let bytes = self.take(n.checked_mul(8).ok_or("length overflow")?)?;
        Ok(bytes
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect())
    }
}

fn decode_demonstrations(bytes: &[u8]) -> Result<Vec<StoredDemonstration>, String> {
    let mut r = Reader(bytes);
    if r.take(MAGIC.len())? != MAGIC {
        return Err("not a demonstration set (bad magic or format version)".into());
    }
    let count = r.u32()?;
    let mut out = Vec::with_capacity(count.min(bytes.len()));
    for _ in 0..count {
        let id_len = r.u32()?;
        let id = std::str::from_utf8(r.take(id_len)?)
            .map_err(|e| format!("demonstration id is not UTF-8: {e}"))?
            .to_string();
        let joint_space = match r.u8()? {
            0 => false,
            1 => true,
            v => return Err(format!("demonstration {id}: joint-space flag {v}")),
        };
        let dim = r.u8()? as usize;
        let n = r.u32()?;
        let times = r.f64s(n)?;
        let positions = r.f64s(n.checked_mul(dim).ok_or("length overflow")?)?;
        let demo =
            Demonstration::from_flat(id, times, &positions, dim).map_err(|e| e.to_string())?;
        out.push(StoredDemonstration { demo, joint_space });
    }
    if !r.0.is_empty() {
        return Err(format!("{} bytes after the last demonstration", r.0.len()));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn demo(id: &str, n: usize, dim: usize, scale: f64) -> StoredDemonstration {
        let rows: Vec<Vec<f64>> = (0..n)
            .map(|i| {
                let t = i as f64 * 0.01;
                let mut r = vec![t];
                r.extend((0..dim).map(|k| scale * (t * (k + 1) as f64).sin() + 1e-300));
                r
            })
            .collect();
        StoredDemonstration {
            demo: Demonstration::from_rows(id, &rows).unwrap(),
            joint_space: dim == 3,
        }
    }

    #[test]
    fn demonstration_sets_round_trip_bit_for_bit_and_hash_by_content() {
        let set = vec![demo("a", 40, 2, 0.1), demo("b-ü", 25, 3, 1.0 / 3.0)];
        let bytes = encode_demonstrations(&set).unwrap();
        assert_eq!(decode_demonstrations(&bytes).unwrap(), set);
        // 8 bytes per number plus a small header per demonstration.
        let numbers = 40 * 3 + 25 * 4;
        assert!(bytes.len() < numbers * 8 + 64, "{}", bytes.len());
        let again = Blob::of(encode_demonstrations(&set.clone()).unwrap());
        assert_eq!(Blob::of(bytes.clone()).key, again.key);
        let other = Blob::of(encode_demonstrations(&set[..1]).unwrap());
        assert_ne!(other.key, again.key);
        assert_eq!(again.key.len(), 64);
    }

    #[test]
    fn damaged_blobs_are_refused_with_the_problem() {
        let bytes = encode_demonstrations(&[demo("a", 10, 2, 1.0)]).unwrap();
        let cut = decode_demonstrations(&bytes[..bytes.len() - 3]).unwrap_err();
        assert!(cut.contains("truncated"), "{cut}");
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(
            decode_demonstrations(&longer)
                .unwrap_err()
                .contains("after the last")
        );
        let mut nan = bytes.clone();
        let at = nan.len() - 8;
        nan[at..].copy_from_slice(&f64::NAN.to_le_bytes());
        assert!(!decode_demonstrations(&nan).unwrap_err().is_empty());
        assert!(
            decode_demonstrations(b"LFDX\x01")
                .unwrap_err()
                .contains("magic")
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 64, rng_seed: proptest::test_runner::RngSeed::Fixed(11), ..ProptestConfig::default() })]
        /// Any byte string decodes to an error or a set that encodes back to
        /// the same bytes (the encoding is canonical).
        #[test]
        fn decoding_never_panics_and_is_canonical(cut in 0usize..400, flip in 0usize..400, bit in 0u8..8) {
            let mut bytes = encode_demonstrations(&[demo("a", 12, 2, 0.5), demo("b", 9, 3, 2.0)]).unwrap();
            let i = flip % bytes.len();
            bytes[i] ^= 1 << bit;
            bytes.truncate(cut.max(1).min(bytes.len()));
            if let Ok(set) = decode_demonstrations(&bytes) {
                prop_assert_eq!(encode_demonstrations(&set).unwrap(), bytes);
            }
        }
    }
}
