//! Embedded ACID backend on redb: one file, crash-safe.
//!
//! # Layout (schema version 2)
//!
//! Five redb tables in one file, laid out as the `layout`
//! module describes:
//! - `meta`: `"schema_version"` -> [`crate::SCHEMA_VERSION`], `"blob_bytes"` ->
//!   the bytes of all blobs;
//! - `heads`: skill id -> JSON [`SkillSummary`] of the latest revision (what
//!   listings read);
//! - `revision_rows`: `(skill id, revision)` -> JSON row (summary and blob
//!   keys), immutable;
//! - `blobs`: `(key, chunk)` -> bytes of a demonstration set or a model,
//!   stored once, in chunks of at most [`BLOB_CHUNK`] bytes (redb gives a
//!   value a run of pages sized to a power of two, so one 72 kB value would
//!   take 128 kB; a chunk fills one page);
//! - `blob_refs`: key -> number of rows that reference it.
//!
//! A file of schema version 1 (`revisions`: `(skill id, revision)` -> a whole
//! JSON record) is migrated when it is opened, in one write transaction: it is
//! all done or, after a crash, not started.
//!
//! # Guarantees
//!
//! - Every write is one redb write transaction committed with
//!   `Durability::Immediate`: when a call returns `Ok`, the change is on disk
//!   and survives a `kill -9` or power loss; a write interrupted before its
//!   commit leaves nothing behind.
//! - redb admits one writer at a time (writes are serialised) and any number
//!   of concurrent readers, which see the last committed state (MVCC).
//! - The compare-and-swap on etag and base revision is done inside the write
//!   transaction, so two writers on the same base cannot both succeed.
//!
//! All redb calls block, so they run on tokio's blocking pool.
use std::path::{Path, PathBuf};
use std::sync::Arc;

use async_trait::async_trait;
use redb::{Database, ReadableDatabase, ReadableTable, ReadableTableMetadata, TableDefinition};

use crate::layout::{Blob, RevisionRow, assemble, listed, split};
use crate::{
    Page, SCHEMA_VERSION, SkillHead, SkillRecord, SkillStore, SkillSummary, StoreError, StoreStats,
    new_etag, now_ms,
};

const META: TableDefinition<&str, u64> = TableDefinition::new("meta");
const HEADS: TableDefinition<&str, &[u8]> = TableDefinition::new("heads");
const ROWS: TableDefinition<(&str, u64), &[u8]> = TableDefinition::new("revision_rows");
const BLOBS: TableDefinition<(&str, u32), &[u8]> = TableDefinition::new("blobs");
/// Largest chunk of a blob: one 4 KiB page less room for the page header and
/// the key. Every page then has redb's smallest size, which keeps the
/// allocator from fragmenting (mixed power-of-two runs left the file about
/// twice the size of its data).
pub const BLOB_CHUNK: usize = 4096 - 128;
const REFS: TableDefinition<&str, u64> = TableDefinition::new("blob_refs");
/// Schema version 1: whole JSON records.
const V1_REVISIONS: TableDefinition<(&str, u64), &[u8]> = TableDefinition::new("revisions");

/// The embedded skill store (redb file).
#[derive(Clone)]
pub struct EmbeddedStore {
    db: Arc<Database>,
    path: PathBuf,
}

impl std::fmt::Debug for EmbeddedStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EmbeddedStore")
            .field("path", &self.path)
            .finish()
    }
}

fn internal(e: impl std::fmt::Display) -> StoreError {
    StoreError::Internal(e.to_string())
}

fn encode<T: serde::Serialize>(v: &T) -> Result<Vec<u8>, StoreError> {
    serde_json::to_vec(v).map_err(internal)
}

fn decode<T: serde::de::DeserializeOwned>(what: &str, bytes: &[u8]) -> Result<T, StoreError> {
    serde_json::from_slice(bytes)
        .map_err(|e| StoreError::Internal(format!("corrupt {what} in the store: {e}")))
}

use crate::token::{bad_token, hex, unhex};

/// Default size of redb's page cache, bytes (64 MiB): sized for a small pod
/// (redb's own default is 1 GiB, which the cache fills as the file grows).
pub const DEFAULT_CACHE_BYTES: usize = 64 * 1024 * 1024;

impl EmbeddedStore {
    /// Opens (or creates) the store file at `path` with a page cache of
    /// [`DEFAULT_CACHE_BYTES`]. Migrates a file of an older schema version;
    /// refuses a file written with a newer one, or a file that is not a redb
    /// database.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, StoreError> {
        Self::open_with_cache(path, DEFAULT_CACHE_BYTES)
    }

    /// [`EmbeddedStore::open`] with a page cache of `cache_bytes` (reads and
    /// the write buffer share it; memory use levels off at about this much
    /// plus the server's own).
    pub fn open_with_cache(path: impl AsRef<Path>, cache_bytes: usize) -> Result<Self, StoreError> {
        let path = path.as_ref().to_path_buf();
        if let Some(parent) = path.parent()
            && !parent.as_os_str().is_empty()
            && !parent.exists()
        {
            std::fs::create_dir_all(parent).map_err(|e| {
                StoreError::Internal(format!("cannot create directory {}: {e}", parent.display()))
            })?;
        }
        let db = redb::Builder::new()
            .set_cache_size(cache_bytes)
            .create(&path)
            .map_err(|e| {
                StoreError::Internal(format!("cannot open store file {}: {e}", path.display()))
            })?;
        let tx = db.begin_write().map_err(internal)?;
        {
            let mut meta = tx.open_table(META).map_err(internal)?;
            let found = meta
                .get("schema_version")
                .map_err(internal)?
                .map(|g| g.value());
            match found {
                None => {
                    meta.insert("schema_version", SCHEMA_VERSION as u64)
                        .map_err(internal)?;
                }
                Some(v) if v > SCHEMA_VERSION as u64 => {
                    return Err(StoreError::Internal(format!(
                        "store file {} has schema version {v}, newer than this server's {SCHEMA_VERSION}; upgrade lfd-server",
                        path.display()
                    )));
                }
                Some(1) => {
                    drop(meta);
                    let migrated = migrate_from_v1(&tx)?;
                    tracing::info!(
                        path = %path.display(),
                        revisions = migrated,
                        "migrated the store from schema version 1 to {SCHEMA_VERSION}"
                    );
                }
                Some(_) => {}
            }
            tx.open_table(HEADS).map_err(internal)?;
            tx.open_table(ROWS).map_err(internal)?;
            tx.open_table(BLOBS).map_err(internal)?;
            tx.open_table(REFS).map_err(internal)?;
        }
        tx.commit().map_err(internal)?;
        Ok(Self {
            db: Arc::new(db),
            path,
        })
    }

    /// Compacts the store file at `path` (which no process may have open):
    /// moves every page towards the start, packs partly filled pages and
    /// truncates the free space. A file that has grown through many writes
    /// carries free pages that later writes reuse; compaction gives them back
    /// to the file system. Opens (and migrates) the file first; returns its
    /// size in bytes before and after.
    pub fn compact(path: impl AsRef<Path>) -> Result<(u64, u64), StoreError> {
        let path = path.as_ref();
        let size = |p: &Path| {
            std::fs::metadata(p)
                .map(|m| m.len())
                .map_err(|e| StoreError::Internal(format!("cannot read {}: {e}", p.display())))
        };
        let store = Self::open(path)?;
        let before = size(path)?;
        let mut db = Arc::into_inner(store.db).ok_or_else(|| {
            StoreError::Internal("the store is still in use; compact it before serving".into())
        })?;
        db.compact(redb::CompactionMode::Maximum)
            .map_err(|e| StoreError::Internal(format!("cannot compact {}: {e}", path.display())))?;
        drop(db);
        Ok((before, size(path)?))
    }

    /// Path of the store file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    async fn blocking<T: Send + 'static>(
        &self,
        f: impl FnOnce(&Database) -> Result<T, StoreError> + Send + 'static,
    ) -> Result<T, StoreError> {
        let db = self.db.clone();
        tokio::task::spawn_blocking(move || f(&db))
            .await
            .map_err(|e| StoreError::Internal(format!("store task failed: {e}")))?
    }
}

/// Rewrites a schema-1 file (whole records) into rows and blobs, inside the
/// caller's write transaction, and drops the old table. Returns the number of
/// revisions moved.
fn migrate_from_v1(tx: &redb::WriteTransaction) -> Result<u64, StoreError> {
    let mut moved = 0;
    {
        let mut writer = Writer::open(tx)?;
        let mut v1_heads = Vec::new();
        for entry in writer.heads.iter().map_err(internal)? {
            let (_, v) = entry.map_err(internal)?;
            v1_heads.push(decode::<SkillHead>("schema-1 skill head", v.value())?);
        }
        let old = tx.open_table(V1_REVISIONS).map_err(internal)?;
        for entry in old.iter().map_err(internal)? {
            let (_, v) = entry.map_err(internal)?;
            let record: SkillRecord = decode("schema-1 skill revision", v.value())?;
            writer.insert_revision(&record)?;
            moved += 1;
        }
        // Revisions came in (id, revision) order, so each head now holds the
        // summary of the skill's newest revision.
        for head in v1_heads {
            let mut summary = writer
                .head(&head.id)?
                .filter(|s| s.revision == head.revision)
                .ok_or_else(|| {
                    StoreError::Internal(format!(
                        "store is inconsistent: head of {} names missing revision {}",
                        head.id, head.revision
                    ))
                })?;
            summary.aliases = head.aliases;
            writer
                .heads
                .insert(head.id.as_str(), encode(&summary)?.as_slice())
                .map_err(internal)?;
        }
        writer
            .meta
            .insert("schema_version", SCHEMA_VERSION as u64)
            .map_err(internal)?;
    }
    tx.delete_table(V1_REVISIONS).map_err(internal)?;
    Ok(moved)
}

/// The tables of a write transaction.
struct Writer<'t> {
    meta: redb::Table<'t, &'static str, u64>,
    heads: redb::Table<'t, &'static str, &'static [u8]>,
    rows: redb::Table<'t, (&'static str, u64), &'static [u8]>,
    blobs: redb::Table<'t, (&'static str, u32), &'static [u8]>,
    refs: redb::Table<'t, &'static str, u64>,
}

impl<'t> Writer<'t> {
    fn open(tx: &'t redb::WriteTransaction) -> Result<Self, StoreError> {
        Ok(Self {
            meta: tx.open_table(META).map_err(internal)?,
            heads: tx.open_table(HEADS).map_err(internal)?,
            rows: tx.open_table(ROWS).map_err(internal)?,
            blobs: tx.open_table(BLOBS).map_err(internal)?,
            refs: tx.open_table(REFS).map_err(internal)?,
        })
    }

    fn head(&self, id: &str) -> Result<Option<SkillSummary>, StoreError> {
        read_head(&self.heads, id)
    }

    /// Stores `record` as a new row referencing its blobs (stored if new),
    /// and makes it the head.
    fn insert_revision(&mut self, record: &SkillRecord) -> Result<(), StoreError> {
        let (row, blobs) = split(record)?;
        for blob in &blobs {
            self.add_ref(blob)?;
        }
        self.rows
            .insert(
                (record.id.as_str(), record.revision),
                encode(&row)?.as_slice(),
            )
            .map_err(internal)?;
        self.heads
            .insert(record.id.as_str(), encode(&record.summary())?.as_slice())
            .map_err(internal)?;
        Ok(())
    }

    fn add_ref(&mut self, blob: &Blob) -> Result<(), StoreError> {
        let refs = self
            .refs
            .get(blob.key.as_str())
            .map_err(internal)?
            .map(|g| g.value())
            .unwrap_or(0);
        if refs == 0 {
            for (i, chunk) in blob.bytes.chunks(BLOB_CHUNK).enumerate() {
                self.blobs
                    .insert((blob.key.as_str(), i as u32), chunk)
                    .map_err(internal)?;
            }
            self.add_blob_bytes(blob.bytes.len() as i64)?;
        }
        self.refs
            .insert(blob.key.as_str(), refs + 1)
            .map_err(internal)?;
        Ok(())
    }

    fn release(&mut self, key: &str) -> Result<(), StoreError> {
        let refs = self
            .refs
            .get(key)
            .map_err(internal)?
            .map(|g| g.value())
            .unwrap_or(0);
        if refs > 1 {
            self.refs.insert(key, refs - 1).map_err(internal)?;
            return Ok(());
        }
        self.refs.remove(key).map_err(internal)?;
        let mut len = 0;
        self.blobs
            .retain_in((key, 0)..=(key, u32::MAX), |_, v| {
                len += v.len();
                false
            })
            .map_err(internal)?;
        self.add_blob_bytes(-(len as i64))
    }

    fn add_blob_bytes(&mut self, delta: i64) -> Result<(), StoreError> {
        let now = self
            .meta
            .get("blob_bytes")
            .map_err(internal)?
            .map(|g| g.value())
            .unwrap_or(0);
        self.meta
            .insert("blob_bytes", now.saturating_add_signed(delta))
            .map_err(internal)?;
        Ok(())
    }
}

fn read_head(
    heads: &impl ReadableTable<&'static str, &'static [u8]>,
    id: &str,
) -> Result<Option<SkillSummary>, StoreError> {
    match heads.get(id).map_err(internal)? {
        Some(g) => Ok(Some(decode("skill head", g.value())?)),
        None => Ok(None),
    }
}

fn read_row(
    rows: &impl ReadableTable<(&'static str, u64), &'static [u8]>,
    id: &str,
    revision: u64,
) -> Result<Option<RevisionRow>, StoreError> {
    match rows.get((id, revision)).map_err(internal)? {
        Some(g) => Ok(Some(decode("skill revision", g.value())?)),
        None => Ok(None),
    }
}

fn read_blob(
    blobs: &impl ReadableTable<(&'static str, u32), &'static [u8]>,
    key: &str,
) -> Result<Vec<u8>, StoreError> {
    let mut out = Vec::new();
    let mut chunks = 0u32;
    for entry in blobs.range((key, 0)..=(key, u32::MAX)).map_err(internal)? {
        let (k, v) = entry.map_err(internal)?;
        if k.value().1 != chunks {
            return Err(StoreError::Internal(format!(
                "store is inconsistent: chunk {chunks} of blob {key} is missing"
            )));
        }
        out.extend_from_slice(v.value());
        chunks += 1;
    }
    if chunks == 0 {
        return Err(StoreError::Internal(format!(
            "store is inconsistent: blob {key} is missing"
        )));
    }
    Ok(out)
}

fn not_found(id: &str) -> StoreError {
    StoreError::NotFound(format!("skill {id}"))
}

#[async_trait]
impl SkillStore for EmbeddedStore {
    async fn create(&self, mut record: SkillRecord) -> Result<SkillRecord, StoreError> {
        self.blocking(move |db| {
            let tx = db.begin_write().map_err(internal)?;
            {
                let mut w = Writer::open(&tx)?;
                if w.head(&record.id)?.is_some() {
                    return Err(StoreError::AlreadyExists(record.id));
                }
                let now = now_ms();
                record.revision = 1;
                record.etag = new_etag(1);
                record.create_time_ms = now;
                record.update_time_ms = now;
                w.insert_revision(&record)?;
            }
            tx.commit().map_err(internal)?;
            Ok(record)
        })
        .await
    }

    async fn get(&self, id: &str, revision: Option<u64>) -> Result<SkillRecord, StoreError> {
        let id = id.to_string();
        self.blocking(move |db| {
            let tx = db.begin_read().map_err(internal)?;
            let heads = tx.open_table(HEADS).map_err(internal)?;
            let head = read_head(&heads, &id)?.ok_or_else(|| not_found(&id))?;
            let rev = revision.unwrap_or(head.revision);
            let rows = tx.open_table(ROWS).map_err(internal)?;
            let row = read_row(&rows, &id, rev)?
                .ok_or_else(|| StoreError::NotFound(format!("revision {rev} of skill {id}")))?;
            let blobs = tx.open_table(BLOBS).map_err(internal)?;
            let demos = read_blob(&blobs, &row.demonstrations_blob)?;
            let model = match &row.model_blob {
                Some(k) => Some(read_blob(&blobs, k)?),
                None => None,
            };
            assemble(row, &demos, model.as_deref())
        })
        .await
    }

    async fn head(&self, id: &str) -> Result<SkillHead, StoreError> {
        let id = id.to_string();
        self.blocking(move |db| {
            let tx = db.begin_read().map_err(internal)?;
            let heads = tx.open_table(HEADS).map_err(internal)?;
            read_head(&heads, &id)?
                .map(|s| SkillHead::of_summary(&s))
                .ok_or_else(|| not_found(&id))
        })
        .await
    }

    async fn list(
        &self,
        page_size: usize,
        page_token: Option<&str>,
    ) -> Result<Page<SkillSummary>, StoreError> {
        let after = match page_token {
            None | Some("") => None,
            Some(t) => Some(
                t.strip_prefix("s")
                    .and_then(unhex)
                    .ok_or_else(|| bad_token(t))?,
            ),
        };
        let page_size = page_size.max(1);
        self.blocking(move |db| {
            let tx = db.begin_read().map_err(internal)?;
            let heads = tx.open_table(HEADS).map_err(internal)?;
            let mut items = Vec::new();
            let mut more = false;
            let lower = match &after {
                Some(a) => std::ops::Bound::Excluded(a.as_str()),
                None => std::ops::Bound::Unbounded,
            };
            let range = heads
                .range((lower, std::ops::Bound::Unbounded))
                .map_err(internal)?;
            for entry in range {
                let (_, v) = entry.map_err(internal)?;
                if items.len() == page_size {
                    more = true;
                    break;
                }
                items.push(decode::<SkillSummary>("skill head", v.value())?);
            }
            let next_page_token = if more {
                items.last().map(|r| format!("s{}", hex(&r.id)))
            } else {
                None
            };
            Ok(Page {
                items,
                next_page_token,
            })
        })
        .await
    }

    async fn revisions(
        &self,
        id: &str,
        page_size: usize,
        page_token: Option<&str>,
    ) -> Result<Page<SkillSummary>, StoreError> {
        let before: Option<u64> = match page_token {
            None | Some("") => None,
            Some(t) => Some(
                t.strip_prefix("r")
                    .and_then(|n| n.parse().ok())
                    .ok_or_else(|| bad_token(t))?,
            ),
        };
        let id = id.to_string();
        let page_size = page_size.max(1);
        self.blocking(move |db| {
            let tx = db.begin_read().map_err(internal)?;
            let heads = tx.open_table(HEADS).map_err(internal)?;
            let head = read_head(&heads, &id)?.ok_or_else(|| not_found(&id))?;
            let rows = tx.open_table(ROWS).map_err(internal)?;
            let blobs = tx.open_table(BLOBS).map_err(internal)?;
            let top = before.unwrap_or(head.revision + 1).min(head.revision + 1);
            let mut items = Vec::new();
            let mut rev = top;
            while rev > 1 && items.len() < page_size {
                rev -= 1;
                if let Some(r) = read_row(&rows, &id, rev)? {
                    let model = match &r.model_blob {
                        Some(k) => Some(read_blob(&blobs, k)?),
                        None => None,
                    };
                    items.push(listed(r, model.as_deref())?);
                }
            }
            let next_page_token = if rev > 1 {
                Some(format!("r{rev}"))
            } else {
                None
            };
            Ok(Page {
                items,
                next_page_token,
            })
        })
        .await
    }

    async fn put(
        &self,
        mut next: SkillRecord,
        expected_etag: Option<&str>,
    ) -> Result<SkillRecord, StoreError> {
        let expected = expected_etag.map(str::to_string);
        self.blocking(move |db| {
            let tx = db.begin_write().map_err(internal)?;
            {
                let mut w = Writer::open(&tx)?;
                let head = w.head(&next.id)?.ok_or_else(|| not_found(&next.id))?;
                if let Some(e) = &expected
                    && *e != head.etag
                {
                    return Err(StoreError::Aborted {
                        id: next.id,
                        expected: e.clone(),
                        current: head.etag,
                    });
                }
                if next.revision != head.revision {
                    return Err(StoreError::Aborted {
                        id: next.id,
                        expected: format!("revision {}", next.revision),
                        current: format!("revision {} (etag {})", head.revision, head.etag),
                    });
                }
                next.revision = head.revision + 1;
                next.etag = new_etag(next.revision);
                next.create_time_ms = head.create_time_ms;
                next.update_time_ms = now_ms();
                w.insert_revision(&next)?;
            }
            tx.commit().map_err(internal)?;
            Ok(next)
        })
        .await
    }

    async fn delete(&self, id: &str, expected_etag: Option<&str>) -> Result<(), StoreError> {
        let id = id.to_string();
        let expected = expected_etag.map(str::to_string);
        self.blocking(move |db| {
            let tx = db.begin_write().map_err(internal)?;
            {
                let mut w = Writer::open(&tx)?;
                let head = w.head(&id)?.ok_or_else(|| not_found(&id))?;
                if let Some(e) = &expected
                    && *e != head.etag
                {
                    return Err(StoreError::Aborted {
                        id,
                        expected: e.clone(),
                        current: head.etag,
                    });
                }
                w.heads.remove(id.as_str()).map_err(internal)?;
                for rev in 1..=head.revision {
                    let row = w
                        .rows
                        .remove((id.as_str(), rev))
                        .map_err(internal)?
                        .map(|g| decode::<RevisionRow>("skill revision", g.value()));
                    if let Some(row) = row {
                        for key in row?.blob_keys() {
                            w.release(key)?;
                        }
                    }
                }
            }
            tx.commit().map_err(internal)?;
            Ok(())
        })
        .await
    }

    async fn ping(&self) -> Result<(), StoreError> {
        self.blocking(|db| {
            let tx = db.begin_read().map_err(internal)?;
            tx.open_table(HEADS).map_err(internal)?;
            Ok(())
        })
        .await
    }

    async fn stats(&self) -> Result<StoreStats, StoreError> {
        let path = self.path.clone();
        self.blocking(move |db| {
            let tx = db.begin_read().map_err(internal)?;
            let meta = tx.open_table(META).map_err(internal)?;
            let (file_bytes, disk_bytes) = file_sizes(&path);
            Ok(StoreStats {
                skills: tx
                    .open_table(HEADS)
                    .map_err(internal)?
                    .len()
                    .map_err(internal)?,
                revisions: tx
                    .open_table(ROWS)
                    .map_err(internal)?
                    .len()
                    .map_err(internal)?,
                blobs: tx
                    .open_table(REFS)
                    .map_err(internal)?
                    .len()
                    .map_err(internal)?,
                blob_bytes: meta
                    .get("blob_bytes")
                    .map_err(internal)?
                    .map(|g| g.value())
                    .unwrap_or(0),
                disk_bytes,
                file_bytes,
            })
        })
        .await
    }
}

/// Length of the file at `path` and the bytes of the blocks it occupies
/// (they differ for a sparse file), 0 and 0 if it cannot be read.
fn file_sizes(path: &Path) -> (u64, u64) {
    let Ok(m) = std::fs::metadata(path) else {
        return (0, 0);
    };
    #[cfg(unix)]
    let on_disk = std::os::unix::fs::MetadataExt::blocks(&m) * 512;
    #[cfg(not(unix))]
    let on_disk = m.len();
    (m.len(), on_disk)
}

#[cfg(test)]
#[allow(clippy::map_entry)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::collections::BTreeMap;

    fn rt() -> tokio::runtime::Runtime {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap()
    }

    fn rec(id: &str, description: &str) -> SkillRecord {
        SkillRecord {
            description: description.into(),
            ..crate::conformance::record(id)
        }
    }

    #[test]
    fn compaction_keeps_everything_and_returns_free_space() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.redb");
        let kept = rt().block_on(async {
            let s = EmbeddedStore::open(&path).unwrap();
            for i in 0..40 {
                let mut r = rec(&format!("s{i}"), "x");
                r.demonstrations = vec![crate::conformance::awkward_demo("d", i as f64)];
                s.create(r).await.unwrap();
            }
            for i in 0..30 {
                s.delete(&format!("s{i}"), None).await.unwrap();
            }
            let mut kept = vec![];
            for i in 30..40 {
                kept.push(s.get(&format!("s{i}"), None).await.unwrap());
            }
            kept
        });
        let (before, after) = EmbeddedStore::compact(&path).unwrap();
        assert!(after < before, "{before} -> {after}");
        rt().block_on(async {
            let s = EmbeddedStore::open(&path).unwrap();
            for r in &kept {
                assert_eq!(&s.get(&r.id, None).await.unwrap(), r);
            }
            let st = s.stats().await.unwrap();
            assert_eq!(st.skills, 10);
            assert_eq!(st.file_bytes, after);
            assert!(
                st.disk_bytes >= st.blob_bytes && st.blob_bytes > 0,
                "{st:?}: the blocks on disk hold less than the blobs"
            );
        });
    }

    #[test]
    fn a_sparse_file_counts_its_blocks_not_its_length() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sparse");
        let f = std::fs::File::create(&path).unwrap();
        f.set_len(64 << 20).unwrap();
        drop(f);
        let (len, on_disk) = super::file_sizes(&path);
        assert_eq!(len, 64 << 20);
        assert!(
            on_disk < len / 2,
            "{on_disk} bytes on disk for an unwritten file"
        );
        assert_eq!(super::file_sizes(&dir.path().join("absent")), (0, 0));
    }

    #[test]
    fn keeps_the_store_semantics() {
        let dir = tempfile::tempdir().unwrap();
        rt().block_on(async {
            let s = Arc::new(EmbeddedStore::open(dir.path().join("s.redb")).unwrap());
            crate::conformance::run(s.clone(), s).await;
        });
    }

    #[test]
    fn committed_data_survives_reopen() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.redb");
        let (a, b) = rt().block_on(async {
            let s = EmbeddedStore::open(&path).unwrap();
            let a = s.create(rec("a", "x")).await.unwrap();
            let b = s.create(rec("b", "y")).await.unwrap();
            let mut b2 = b.clone();
            b2.aliases.insert("prod".into(), 1);
            let b2 = s.put(b2, None).await.unwrap();
            (a, b2)
        });
        rt().block_on(async {
            let s = EmbeddedStore::open(&path).unwrap();
            assert_eq!(s.get("a", None).await.unwrap(), a);
            assert_eq!(s.get("b", None).await.unwrap(), b);
            assert_eq!(s.head("b").await.unwrap().aliases.get("prod"), Some(&1));
            let page = s.list(10, None).await.unwrap();
            assert_eq!(page.items, vec![a.summary(), b.summary()]);
        });
    }

    #[test]
    fn refuses_newer_schema_and_non_redb_files() {
        let dir = tempfile::tempdir().unwrap();
        let junk = dir.path().join("junk.redb");
        std::fs::write(&junk, b"this is not a database at all, not even close....").unwrap();
        assert!(EmbeddedStore::open(&junk).is_err());
        let p = dir.path().join("s.redb");
        {
            let db = Database::create(&p).unwrap();
            let tx = db.begin_write().unwrap();
            tx.open_table(META)
                .unwrap()
                .insert("schema_version", 99u64)
                .unwrap();
            tx.commit().unwrap();
        }
        let e = EmbeddedStore::open(&p).unwrap_err().to_string();
        assert!(e.contains("schema version 99"), "{e}");
    }

    #[derive(Debug, Clone)]
    enum Op {
        Create(usize),
        Put {
            id: usize,
            fresh_etag: bool,
            stale_base: bool,
        },
        Delete {
            id: usize,
            fresh_etag: bool,
        },
        List(usize),
    }

    fn op() -> impl Strategy<Value = Op> {
        prop_oneof![
            (0..4usize).prop_map(Op::Create),
            (0..4usize, any::<bool>(), any::<bool>()).prop_map(|(id, fresh_etag, stale_base)| {
                Op::Put {
                    id,
                    fresh_etag,
                    stale_base,
                }
            }),
            (0..4usize, any::<bool>()).prop_map(|(id, fresh_etag)| Op::Delete { id, fresh_etag }),
            (1..4usize).prop_map(Op::List),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 24, rng_seed: proptest::test_runner::RngSeed::Fixed(7), ..ProptestConfig::default() })]
        /// A random sequence of operations agrees with an in-memory model:
        /// every accepted write is one new revision, every refused one
        /// changes nothing.
        #[test]
        fn random_ops_match_a_model(ops in proptest::collection::vec(op(), 1..16)) {
            let dir = tempfile::tempdir().unwrap();
            rt().block_on(async {
                let s = EmbeddedStore::open(dir.path().join("p.redb")).unwrap();
                // Model: id -> list of revisions (descriptions).
                let mut model: BTreeMap<String, Vec<SkillRecord>> = BTreeMap::new();
                for (step, op) in ops.iter().enumerate() {
                    match op {
                        Op::Create(i) => {
                            let id = format!("s{i}");
                            let r = s.create(rec(&id, &format!("c{step}"))).await;
                            if model.contains_key(&id) {
                                prop_assert!(matches!(r, Err(StoreError::AlreadyExists(_))));
                            } else {
                                model.insert(id, vec![r.unwrap()]);
                            }
                        }
                        Op::Put { id, fresh_etag, stale_base } => {
                            let id = format!("s{id}");
                            let Some(revs) = model.get_mut(&id) else {
                                let r = s.put(rec(&id, "x"), None).await;
                                prop_assert!(matches!(r, Err(StoreError::NotFound(_))));
                                continue;
                            };
                            let latest = revs.last().unwrap().clone();
                            let mut next = latest.clone();
                            next.description = format!("p{step}");
                            if *stale_base { next.revision -= 1; }
                            let etag = if *fresh_etag { latest.etag.clone() } else { "bogus".into() };
                            let r = s.put(next, Some(&etag)).await;
                            if *fresh_etag && !*stale_base {
                                let r = r.unwrap();
                                prop_assert_eq!(r.revision, latest.revision + 1);
                                revs.push(r);
                            } else {
                                prop_assert!(matches!(r, Err(StoreError::Aborted { .. })), "expected Aborted");
                            }
                        }
                        Op::Delete { id, fresh_etag } => {
                            let id = format!("s{id}");
                            let etag = match (model.get(&id), fresh_etag) {
                                (Some(revs), true) => revs.last().unwrap().etag.clone(),
                                _ => "bogus".into(),
                            };
                            let r = s.delete(&id, Some(&etag)).await;
                            match (model.contains_key(&id), fresh_etag) {
                                (false, _) => prop_assert!(matches!(r, Err(StoreError::NotFound(_)))),
                                (true, true) => { r.unwrap(); model.remove(&id); }
                                (true, false) => prop_assert!(matches!(r, Err(StoreError::Aborted { .. })), "expected Aborted"),
                            }
                        }
                        Op::List(n) => {
                            let mut token: Option<String> = None;
                            let mut all = vec![];
                            loop {
                                let p = s.list(*n, token.as_deref()).await.unwrap();
                                prop_assert!(p.items.len() <= *n);
                                all.extend(p.items);
                                match p.next_page_token { Some(t) => token = Some(t), None => break }
                            }
                            let want: Vec<SkillSummary> = model.values().map(|v| v.last().unwrap().summary()).collect();
                            prop_assert_eq!(all, want);
                        }
                    }
                }
                for (id, revs) in &model {
                    for r in revs {
                        prop_assert_eq!(&s.get(id, Some(r.revision)).await.unwrap(), r);
                    }
                    prop_assert_eq!(s.head(id).await.unwrap(), SkillHead::of(revs.last().unwrap()));
                }
                Ok(())
            })?;
        }
    }
}
