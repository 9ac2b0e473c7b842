//! Content-addressed mesh files: `DIR/meshes/ab/abcdef...` (the full hex hash, under a directory
//! named by its first two digits). Written to a temporary file in `DIR/meshes/tmp`, fsynced,
//! renamed into place, and the directory fsynced, so a blob is either absent or complete.

use std::collections::BTreeSet;
use std::fs::{self, File, OpenOptions};
use std::io::{ErrorKind, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::StoreError;
use crate::ids::ContentHash;

static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

#[derive(Debug)]
pub(crate) struct Blobs {
    root: PathBuf,
    tmp: PathBuf,
}

fn fsync_dir(path: &Path) -> Result<(), StoreError> {
    File::open(path)
        .and_then(|d| d.sync_all())
        .map_err(|e| StoreError::io("fsync directory", path, e))
}

fn create_dir(path: &Path) -> Result<bool, StoreError> {
    match fs::create_dir(path) {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == ErrorKind::AlreadyExists => Ok(false),
        Err(e) => Err(StoreError::io("create directory", path, e)),
    }
}

impl Blobs {
    /// Opens (creating) `root`, and removes temporary files left by a crash.
    pub(crate) fn open(root: PathBuf) -> Result<Self, StoreError> {
        let tmp = root.join("tmp");
        fs::create_dir_all(&tmp).map_err(|e| StoreError::io("create directory", &tmp, e))?;
        let entries = fs::read_dir(&tmp).map_err(|e| StoreError::io("list", &tmp, e))?;
        for entry in entries {
            let entry = entry.map_err(|e| StoreError::io("list", &tmp, e))?;
            let p = entry.path();
            fs::remove_file(&p).map_err(|e| StoreError::io("remove", &p, e))?;
        }
        Ok(Blobs { root, tmp })
    }

    pub(crate) fn path(&self, hash: &ContentHash) -> PathBuf {
        // The name is the hash's hex digits only: never built from user input.
        let hex = hash.to_string();
        self.root.join(&hex[..2]).join(hex)
    }

    pub(crate) fn exists(&self, hash: &ContentHash) -> Result<bool, StoreError> {
        let p = self.path(hash);
        match fs::metadata(&p) {
            Ok(m) => Ok(m.is_file()),
            Err(e) if e.kind() == ErrorKind::NotFound => Ok(false),
            Err(e) => Err(StoreError::io("stat", p, e)),
        }
    }

    /// Durably writes `bytes` under `hash`. Idempotent: an existing blob is kept only when its
    /// bytes still hash to its name (a torn or corrupted file is replaced).
    pub(crate) fn put(&self, hash: &ContentHash, bytes: &[u8]) -> Result<(), StoreError> {
        let actual = ContentHash::of(bytes);
        if actual != *hash {
            return Err(StoreError::HashMismatch { expected: *hash, actual });
        }
        let dest = self.path(hash);
        if let Ok(m) = fs::metadata(&dest) {
            if m.is_file() && m.len() == bytes.len() as u64 && self.get(hash).is_ok() {
                return Ok(());
            }
        }
        let dir = dest.parent().expect("blob path has a parent").to_path_buf();
        if create_dir(&dir)? {
            fsync_dir(&self.root)?;
        }
        let n = TMP_COUNTER.fetch_add(1, Ordering::Relaxed);
        let tmp = self.tmp.join(format!("{}-{}-{n}.tmp", hash, std::process::id()));
        let write = || -> std::io::Result<()> {
            let mut f = OpenOptions::new().write(true).create_new(true).open(&tmp)?;
            f.write_all(bytes)?;
            f.sync_all()
        };
        if let Err(e) = write() {
            let _ = fs::remove_file(&tmp);
            return Err(StoreError::io("write", &tmp, e));
        }
        if let Err(e) = fs::rename(&tmp, &dest) {
            let _ = fs::remove_file(&tmp);
            return Err(StoreError::io("rename", &dest, e));
        }
        fsync_dir(&dir)
    }

    /// Reads a blob and checks it still hashes to its name.
    pub(crate) fn get(&self, hash: &ContentHash) -> Result<Vec<u8>, StoreError> {
        let p = self.path(hash);
        let mut f = match File::open(&p) {
            Ok(f) => f,
            Err(e) if e.kind() == ErrorKind::NotFound => {
                return Err(StoreError::BlobMissing(*hash))
            }
            Err(e) => return Err(StoreError::io("open", p, e)),
        };
        let mut bytes = Vec::new();
        f.read_to_end(&mut bytes).map_err(|e| StoreError::io("read", &p, e))?;
        if ContentHash::of(&bytes) != *hash {
            return Err(StoreError::BlobCorrupt(*hash));
        }
        Ok(bytes)
    }

    /// Removes a blob (after its shape was deleted), its directory synced unless `unsynced`
    /// collects it (then the caller syncs those directories with [`Blobs::sync_dirs`], once
    /// each however many blobs went from it). Missing is fine.
    pub(crate) fn remove(
        &self,
        hash: &ContentHash,
        unsynced: Option<&mut BTreeSet<PathBuf>>,
    ) -> Result<(), StoreError> {
        let p = self.path(hash);
        match fs::remove_file(&p) {
            Ok(()) => {
                let dir = p.parent().expect("blob path has a parent");
                match unsynced {
                    Some(dirs) => {
                        if !dirs.contains(dir) {
                            dirs.insert(dir.to_owned());
                        }
                        Ok(())
                    }
                    None => fsync_dir(dir),
                }
            }
            Err(e) if e.kind() == ErrorKind::NotFound => Ok(()),
            Err(e) => Err(StoreError::io("remove", p, e)),
        }
    }

    /// Syncs the directories [`Blobs::remove`] collected.
    pub(crate) fn sync_dirs(dirs: &BTreeSet<PathBuf>) -> Result<(), StoreError> {
        dirs.iter().try_for_each(|d| fsync_dir(d))
    }
}
