//! [`DbSeal`]: what the database's files look like, to tell later whether anything wrote to
//! the store since.
//!
//! Every write that sled persists changes one of its files (`DIR/db/...`): their sizes and
//! modification times. A seal records them, and [`DbSeal::current`] (taken before the
//! database is opened) equals a seal taken after the last flush of a store only if no process
//! (this binary, an older one, `tdsearch import`, ...) has written to it since. It is what lets
//! a caller trust a copy of the store's state made at that flush (the engine's warm start);
//! anything it cannot read counts as changed.

use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

use crate::error::StoreError;
use crate::Store;

/// The sizes and modification times of the database's files (see the module docs).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DbSeal {
    /// (path under `DIR/db`, length, modification time in ns since the Unix epoch), sorted.
    files: Vec<(String, u64, u128)>,
}

impl DbSeal {
    /// The seal of the database in data directory `dir` as it is on disk now (call it before
    /// [`Store::open`]: opening may write). Errors if the directory cannot be read.
    pub fn current(dir: &Path) -> Result<DbSeal, StoreError> {
        let root = dir.join("db");
        let mut files = Vec::new();
        let mut todo: Vec<PathBuf> = vec![root.clone()];
        while let Some(d) = todo.pop() {
            let entries = std::fs::read_dir(&d).map_err(|e| StoreError::io("read", &d, e))?;
            for entry in entries {
                let entry = entry.map_err(|e| StoreError::io("read", &d, e))?;
                let path = entry.path();
                let meta = entry.metadata().map_err(|e| StoreError::io("stat", &path, e))?;
                if meta.is_dir() {
                    todo.push(path);
                    continue;
                }
                let modified = meta
                    .modified()
                    .ok()
                    .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
                    .map_or(0, |d| d.as_nanos());
                let name = path.strip_prefix(&root).unwrap_or(&path).to_string_lossy().into_owned();
                files.push((name, meta.len(), modified));
            }
        }
        files.sort();
        Ok(DbSeal { files })
    }

    /// Bytes that [`DbSeal::from_bytes`] reads back.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::new();
        out.extend_from_slice(&(self.files.len() as u32).to_le_bytes());
        for (name, len, modified) in &self.files {
            out.extend_from_slice(&(name.len() as u32).to_le_bytes());
            out.extend_from_slice(name.as_bytes());
            out.extend_from_slice(&len.to_le_bytes());
            out.extend_from_slice(&modified.to_le_bytes());
        }
        out
    }

    /// Reads [`DbSeal::to_bytes`] from the front of `b`; returns the seal and the bytes used,
    /// or `None` if they are not a seal.
    pub fn from_bytes(b: &[u8]) -> Option<(DbSeal, usize)> {
        let mut at = 0usize;
        let mut take = |n: usize| -> Option<&[u8]> {
            let s = b.get(at..at.checked_add(n)?)?;
            at += n;
            Some(s)
        };
        let count = u32::from_le_bytes(take(4)?.try_into().ok()?) as usize;
        // Each entry takes at least 28 bytes: a count larger than the input is not a seal.
        if count > b.len() / 28 {
            return None;
        }
        let mut files = Vec::with_capacity(count);
        for _ in 0..count {
            let n = u32::from_le_bytes(take(4)?.try_into().ok()?) as usize;
            let name = std::str::from_utf8(take(n)?).ok()?.to_owned();
            let len = u64::from_le_bytes(take(8)?.try_into().ok()?);
            let modified = u128::from_le_bytes(take(16)?.try_into().ok()?);
            files.push((name, len, modified));
        }
        Some((DbSeal { files }, at))
    }
}

impl Store {
    /// Flushes, then seals the database ([`DbSeal`]): call it when nothing writes to the
    /// store any more (at shutdown, after the last write); a [`DbSeal::current`] equal to it
    /// later means no write came after.
    pub fn seal(&self) -> Result<DbSeal, StoreError> {
        self.flush()?;
        DbSeal::current(&self.inner.dir)
    }

    /// Sets the shape count [`Store::shape_count`] keeps without counting the records: for a
    /// caller that opened the store with a verified copy of every record made when it was
    /// sealed ([`DbSeal`]), where `n` is their number. Call it before anything writes.
    pub fn assume_shape_count(&self, n: usize) {
        let i = &*self.inner;
        let _exclusive = i.write_gate.write().unwrap_or_else(|p| p.into_inner());
        i.shape_count
            .store(i64::try_from(n).unwrap_or(i64::MAX), std::sync::atomic::Ordering::Relaxed);
        i.shapes_counted.store(true, std::sync::atomic::Ordering::Release);
    }
}
