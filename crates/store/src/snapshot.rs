//! Snapshots: a consistent copy of a running store in one file, and a new store restored from
//! one.
//!
//! Consistency: every write of the store holds the write gate shared; [`Store::snapshot`]
//! holds it exclusively while it copies the database's trees, so the copy is one point in
//! time (writes wait meanwhile; reads never do). It then releases the gate and copies the mesh
//! blobs the copied records name while holding the blob lock shared: uploads go on, deletes
//! (which remove blob files) wait until the copy ends.
//!
//! The file (`tdsearch snapshot`, version 1), everything big-endian:
//!
//! ```text
//! magic  b"TDSNAP\0\x01"
//! record*  one of
//!   1 u32 len, JSON manifest ([`SnapshotInfo`])
//!   2 u8 name_len, tree name, u32 key_len, key, u32 value_len, value   (one entry of a tree)
//!   3 32-byte content hash, u64 len, mesh bytes                        (one blob)
//! 0 32-byte blake3 of every byte before the hash (this record's 0 included)
//! ```
//!
//! [`Store::restore`] checks the hash before it keeps anything, checks each blob against its
//! content hash, and refuses a snapshot of a newer schema than this binary's.

use std::io::{Read, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::codec::{self, tree};
use crate::error::StoreError;
use crate::ids::ContentHash;
use crate::store::{now_ms, Store};

const MAGIC: &[u8; 8] = b"TDSNAP\0\x01";
const MANIFEST: u8 = 1;
const ENTRY: u8 = 2;
const BLOB: u8 = 3;
const END: u8 = 0;
/// The trees a snapshot holds (every tree of the schema).
const TREES: [&str; 12] = [
    tree::META,
    tree::SHAPES,
    tree::BY_HASH,
    tree::BY_LABEL,
    tree::BY_EXTERNAL,
    tree::COLLECTIONS,
    tree::BY_COLLECTION,
    tree::DESCRIPTORS,
    tree::FIELDS,
    tree::JOBS,
    tree::PENDING,
    tree::INFLIGHT,
];
/// Largest record a reader accepts (a mesh blob; far above the server's upload limit).
const MAX_RECORD: u64 = 1 << 34;

/// What a snapshot holds, written first in the file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SnapshotInfo {
    /// The snapshot file format (1).
    pub format: u32,
    /// The store schema version of the copied database.
    pub schema_version: u32,
    /// When the copy was taken, milliseconds since the Unix epoch.
    pub created_at_ms: u64,
    /// Shapes in it.
    pub shapes: u64,
    /// Tree entries in it (all trees).
    pub entries: u64,
    /// Mesh blobs in it.
    pub blobs: u64,
}

/// A writer that hashes what goes through it.
struct Hashing<W> {
    inner: W,
    hash: blake3::Hasher,
}

impl<W: Write> Write for Hashing<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hash.update(&buf[..n]);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// A reader that hashes what comes through it.
struct HashingReader<R> {
    inner: R,
    hash: blake3::Hasher,
}

impl<R: Read> Read for HashingReader<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.hash.update(&buf[..n]);
        Ok(n)
    }
}

fn io_err(op: &'static str) -> impl Fn(std::io::Error) -> StoreError {
    move |e| StoreError::io(op, "snapshot", e)
}

fn bad(detail: impl Into<String>) -> StoreError {
    StoreError::corrupt("snapshot", detail)
}

impl Store {
    /// Writes a consistent snapshot of this store (records, descriptors, jobs, mesh blobs) to
    /// `out` (see the module docs for the format and what waits meanwhile). Returns what it
    /// holds. Call it from a blocking thread.
    ///
    /// # Errors
    /// Reading the store or writing `out` failed; a record names a blob that is missing.
    pub fn snapshot(&self, out: impl Write) -> Result<SnapshotInfo, StoreError> {
        let i = &*self.inner;
        let mut w = Hashing { inner: out, hash: blake3::Hasher::new() };
        w.write_all(MAGIC).map_err(io_err("write"))?;
        let write_entry = |w: &mut Hashing<_>, name: &str, k: &[u8], v: &[u8]| {
            let mut head = Vec::with_capacity(16 + name.len());
            head.push(ENTRY);
            head.push(name.len() as u8);
            head.extend_from_slice(name.as_bytes());
            head.extend_from_slice(&(k.len() as u32).to_be_bytes());
            w.write_all(&head)?;
            w.write_all(k)?;
            w.write_all(&(v.len() as u32).to_be_bytes())?;
            w.write_all(v)
        };
        let (mut entries, mut shapes) = (0u64, 0u64);
        let mut hashes: Vec<ContentHash> = Vec::new();
        let (gate, blob_guard);
        {
            // Every writer holds the gate shared: nothing changes while the trees are copied.
            gate = i.write_gate.write().unwrap_or_else(|p| p.into_inner());
            for name in TREES {
                let t = i.db.open_tree(name)?;
                for kv in t.iter() {
                    let (k, v) = kv?;
                    if name == tree::SHAPES {
                        let id = codec::decode_shape_id(tree::SHAPES, &k)?;
                        hashes.push(codec::decode_shape(id, &v)?.mesh_hash);
                        shapes += 1;
                    }
                    write_entry(&mut w, name, &k, &v).map_err(io_err("write"))?;
                    entries += 1;
                }
            }
            // The blobs of the copied records must outlive the copy: deletes wait for it.
            blob_guard = i.blob_lock.read().unwrap_or_else(|p| p.into_inner());
        }
        drop(gate);
        hashes.sort_unstable();
        hashes.dedup();
        for h in &hashes {
            let bytes = i.blobs.get(h)?;
            w.write_all(&[BLOB]).map_err(io_err("write"))?;
            w.write_all(h.as_bytes()).map_err(io_err("write"))?;
            w.write_all(&(bytes.len() as u64).to_be_bytes()).map_err(io_err("write"))?;
            w.write_all(&bytes).map_err(io_err("write"))?;
        }
        drop(blob_guard);
        let info = SnapshotInfo {
            format: 1,
            schema_version: self.schema_version(),
            created_at_ms: now_ms(),
            shapes,
            entries,
            blobs: hashes.len() as u64,
        };
        let manifest = serde_json::to_vec(&info).map_err(|e| bad(e.to_string()))?;
        w.write_all(&[MANIFEST]).map_err(io_err("write"))?;
        w.write_all(&(manifest.len() as u32).to_be_bytes()).map_err(io_err("write"))?;
        w.write_all(&manifest).map_err(io_err("write"))?;
        w.write_all(&[END]).map_err(io_err("write"))?;
        let digest = w.hash.finalize();
        let mut out = w.inner;
        out.write_all(digest.as_bytes()).map_err(io_err("write"))?;
        out.flush().map_err(io_err("flush"))?;
        Ok(info)
    }

    /// Creates a new store in `dir` (which must not exist, or be empty) from a snapshot, and
    /// opens it. Nothing is left in `dir` when the snapshot is damaged (its hash, a blob's
    /// content hash, or its structure does not check) or of a newer schema.
    ///
    /// # Errors
    /// [`StoreError::Corrupt`] for a damaged snapshot; I/O errors.
    pub fn restore(snapshot: impl Read, dir: &Path) -> Result<(Store, SnapshotInfo), StoreError> {
        if dir.exists()
            && std::fs::read_dir(dir).map_err(|e| StoreError::io("read", dir, e))?.next().is_some()
        {
            return Err(StoreError::Invalid(format!(
                "{} is not empty: a snapshot is restored into a new data directory",
                dir.display()
            )));
        }
        let result = restore_into(snapshot, dir);
        if result.is_err() {
            let _ = std::fs::remove_dir_all(dir);
        }
        result
    }
}

/// `n` bytes. The buffer grows with what is actually read, so a damaged length field cannot
/// make it allocate more than the file holds.
fn read_exact<R: Read>(r: &mut R, n: usize) -> Result<Vec<u8>, StoreError> {
    let mut buf = Vec::with_capacity(n.min(1 << 20));
    r.by_ref().take(n as u64).read_to_end(&mut buf).map_err(io_err("read"))?;
    if buf.len() != n {
        return Err(bad("the snapshot ends early"));
    }
    Ok(buf)
}

fn read_u32<R: Read>(r: &mut R) -> Result<u32, StoreError> {
    let b = read_exact(r, 4)?;
    Ok(u32::from_be_bytes([b[0], b[1], b[2], b[3]]))
}

fn restore_into(snapshot: impl Read, dir: &Path) -> Result<(Store, SnapshotInfo), StoreError> {
    let mut r =
        HashingReader { inner: std::io::BufReader::new(snapshot), hash: blake3::Hasher::new() };
    if read_exact(&mut r, MAGIC.len())? != MAGIC {
        return Err(bad("not a tdsearch snapshot (or a newer format)"));
    }
    std::fs::create_dir_all(dir).map_err(|e| StoreError::io("create directory", dir, e))?;
    // The trees go into a bare sled database first; the store opens it (and upgrades an
    // older schema) only once the whole file checked.
    let db = sled::Config::new().path(dir.join("db")).open()?;
    let blobs = crate::blobs::Blobs::open(dir.join("meshes"))?;
    let mut info: Option<SnapshotInfo> = None;
    let (mut entries, mut nblobs) = (0u64, 0u64);
    loop {
        let kind = read_exact(&mut r, 1)?[0];
        match kind {
            ENTRY => {
                let name_len = read_exact(&mut r, 1)?[0] as usize;
                let name = String::from_utf8(read_exact(&mut r, name_len)?)
                    .map_err(|_| bad("a tree name is not UTF-8"))?;
                if !TREES.contains(&name.as_str()) {
                    return Err(bad(format!("unknown tree `{name}`")));
                }
                let n = read_u32(&mut r)? as usize;
                let k = read_exact(&mut r, n)?;
                let n = read_u32(&mut r)? as usize;
                let v = read_exact(&mut r, n)?;
                db.open_tree(&name)?.insert(k, v)?;
                entries += 1;
            }
            BLOB => {
                let h: [u8; 32] =
                    read_exact(&mut r, 32)?.try_into().map_err(|_| bad("short blob hash"))?;
                let hash = ContentHash::from_bytes(h);
                let len_b = read_exact(&mut r, 8)?;
                let len = u64::from_be_bytes(len_b.try_into().map_err(|_| bad("short length"))?);
                if len > MAX_RECORD {
                    return Err(bad(format!("a blob of {len} bytes")));
                }
                let bytes = read_exact(&mut r, len as usize)?;
                // Checks the bytes against their content hash.
                blobs.put(&hash, &bytes).map_err(|e| bad(format!("blob {hash}: {e}")))?;
                nblobs += 1;
            }
            MANIFEST => {
                let n = read_u32(&mut r)? as usize;
                let m = read_exact(&mut r, n)?;
                info = Some(serde_json::from_slice(&m).map_err(|e| bad(format!("manifest: {e}")))?);
            }
            END => {
                let computed = r.hash.finalize();
                let stored = read_exact(&mut r.inner, 32)?;
                if computed.as_bytes()[..] != stored[..] {
                    return Err(bad("the snapshot's checksum does not match: it is damaged"));
                }
                break;
            }
            k => return Err(bad(format!("unknown record kind {k}"))),
        }
    }
    let info = info.ok_or_else(|| bad("the snapshot has no manifest"))?;
    if info.entries != entries || info.blobs != nblobs {
        return Err(bad(format!(
            "the manifest counts {} entries and {} blobs, the file holds {entries} and {nblobs}",
            info.entries, info.blobs
        )));
    }
    if info.schema_version > crate::SCHEMA_VERSION {
        return Err(StoreError::SchemaTooNew {
            found: info.schema_version,
            supported: crate::SCHEMA_VERSION,
        });
    }
    db.flush()?;
    drop(db);
    let store = Store::open(dir)?;
    Ok((store, info))
}
