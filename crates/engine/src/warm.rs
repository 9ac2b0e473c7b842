//! The warm start: what [`Engine::open`](crate::Engine::open) reads from the store (every
//! shape's name, label, collection, metadata and descriptor id; the stored vectors of the
//! loaded descriptor ids; the known descriptor ids), written by a clean shutdown to one file,
//! `DATA_DIR/warm-start`, and read back at the next start instead of the two passes over the
//! store (at a million shapes those passes take seconds: sled reads and decodes every record).
//!
//! The file is trusted only when nothing can have changed since it was written:
//!
//! - it starts with the store's [`DbSeal`] taken after the last flush, and a start uses it
//!   only if the seal of the database's files, taken before the database is opened, is the
//!   same: any process that wrote to the store since (this binary, an older one, `tdsearch
//!   import`, `restore`) changed those files;
//! - it ends with the blake3 hash of everything before, checked as it is read (a torn or
//!   damaged file is not used);
//! - a start removes it, used or not, so it serves one start at most;
//! - a crash writes none, and a start that finds anything wrong (another seal, a wanted
//!   descriptor id it does not hold, a bad hash, a short or oversized entry) reads the store.
//!
//! Layout (little-endian): `TDSWARM1`; the seal; the known descriptor ids; the shapes (id,
//! collection and descriptor id as indexes into a table that grows as they come, name,
//! label, metadata as JSON); per descriptor id its rows (id, `dim` f32), each section after
//! a `1` byte and a `0` byte after the last; the hash. The engine calls this from its open
//! and its shutdown, on blocking threads.

use std::collections::{BTreeSet, HashMap};
use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use tdsearch_index::FlatIndex;
use tdsearch_store::{DbSeal, Metadata, ShapeId};

/// The file's name in the data directory.
const FILE: &str = "warm-start";
const MAGIC: &[u8; 8] = b"TDSWARM1";
/// The longest string (name, label, id, metadata JSON) an entry may hold: a larger length
/// means the file is damaged (the store's own limits are far below).
const MAX_STRING: usize = 64 << 20;
/// Marks an absent name, label or metadata.
const NONE: u32 = u32::MAX;

/// One shape's entry, as written.
pub(crate) struct ShapeOut<'a> {
    pub id: ShapeId,
    pub collection: &'a str,
    pub descriptor: &'a str,
    pub name: Option<&'a str>,
    pub label: Option<&'a str>,
    pub metadata: Option<&'a Metadata>,
}

/// One shape's entry, as read: collection and descriptor id index [`Warm::strings`].
pub(crate) struct ShapeIn {
    pub id: ShapeId,
    pub collection: u32,
    pub descriptor: u32,
    pub name: Option<String>,
    pub label: Option<String>,
    pub metadata: Option<Metadata>,
}

/// What a warm start read.
pub(crate) struct Warm {
    /// The known descriptor ids.
    pub known: BTreeSet<String>,
    /// The collections and descriptor ids the shapes name.
    pub strings: Vec<String>,
    /// Every shape.
    pub shapes: Vec<ShapeIn>,
    /// The vectors of each wanted descriptor id (every one of them is here).
    pub vectors: HashMap<String, FlatIndex<ShapeId>>,
}

/// The path of the file in `data_dir`.
pub(crate) fn path(data_dir: &Path) -> PathBuf {
    data_dir.join(FILE)
}

/// Where [`Writer`] writes before the file is complete.
fn tmp_path(data_dir: &Path) -> PathBuf {
    data_dir.join(format!("{FILE}.tmp"))
}

/// Removes what a save that failed or was interrupted left.
pub(crate) fn remove_partial(data_dir: &Path) {
    let _ = std::fs::remove_file(tmp_path(data_dir));
}

/// A file that hashes what goes through it: everything written, or what is read before
/// `limit` (the hash at the end of the file is read through it but not hashed). Sits under
/// the buffer, so the hasher gets large blocks.
struct Hashing {
    file: File,
    hasher: blake3::Hasher,
    at: u64,
    limit: u64,
}

impl Write for Hashing {
    fn write(&mut self, b: &[u8]) -> io::Result<usize> {
        let n = self.file.write(b)?;
        self.hasher.update(&b[..n]);
        Ok(n)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.file.flush()
    }
}

impl Read for Hashing {
    fn read(&mut self, b: &mut [u8]) -> io::Result<usize> {
        let n = self.file.read(b)?;
        let hashed = usize::try_from(self.limit.saturating_sub(self.at)).unwrap_or(usize::MAX);
        self.hasher.update(&b[..n.min(hashed)]);
        self.at += n as u64;
        Ok(n)
    }
}

/// Writes the file, section by section ([`Writer::shape`], then [`Writer::vectors`] per
/// descriptor id), then [`Writer::finish`] puts it in place.
pub(crate) struct Writer {
    w: BufWriter<Hashing>,
    tmp: PathBuf,
    dir: PathBuf,
    table: HashMap<String, u32>,
    bytes: u64,
    /// Shapes announced by [`Writer::create`] and not written yet.
    shapes_left: usize,
}

impl Writer {
    /// Starts the file (a temporary one beside it) with `seal`, the `known` descriptor ids
    /// and the number of shapes that follow.
    pub(crate) fn create(
        data_dir: &Path,
        seal: &DbSeal,
        known: &BTreeSet<String>,
        shapes: usize,
    ) -> io::Result<Writer> {
        let tmp = tmp_path(data_dir);
        let file = File::create(&tmp)?;
        let hashing = Hashing { file, hasher: blake3::Hasher::new(), at: 0, limit: 0 };
        let mut w = Writer {
            w: BufWriter::with_capacity(1 << 20, hashing),
            tmp,
            dir: data_dir.to_path_buf(),
            table: HashMap::new(),
            bytes: 0,
            shapes_left: shapes,
        };
        w.put(MAGIC)?;
        let seal = seal.to_bytes();
        w.put(&(seal.len() as u64).to_le_bytes())?;
        w.put(&seal)?;
        w.put(&(known.len() as u32).to_le_bytes())?;
        for k in known {
            w.put_str(Some(k))?;
        }
        w.put(&(shapes as u64).to_le_bytes())?;
        Ok(w)
    }

    fn put(&mut self, b: &[u8]) -> io::Result<()> {
        self.bytes += b.len() as u64;
        self.w.write_all(b)
    }

    fn put_str(&mut self, s: Option<&str>) -> io::Result<()> {
        match s {
            Some(s) => {
                self.put(&(s.len() as u32).to_le_bytes())?;
                self.put(s.as_bytes())
            }
            None => self.put(&NONE.to_le_bytes()),
        }
    }

    /// A collection or descriptor id: its index in the table, followed by the string when it
    /// is new (its index is then the table's length).
    fn put_interned(&mut self, s: &str) -> io::Result<()> {
        match self.table.get(s) {
            Some(&i) => self.put(&i.to_le_bytes()),
            None => {
                let i = self.table.len() as u32;
                self.table.insert(s.to_owned(), i);
                self.put(&i.to_le_bytes())?;
                self.put_str(Some(s))
            }
        }
    }

    /// One shape (exactly as many as [`Writer::create`] was told).
    pub(crate) fn shape(&mut self, s: &ShapeOut<'_>) -> io::Result<()> {
        self.shapes_left = self
            .shapes_left
            .checked_sub(1)
            .ok_or_else(|| io::Error::other("more shapes than announced"))?;
        self.put(&s.id.as_u128().to_le_bytes())?;
        self.put_interned(s.collection)?;
        self.put_interned(s.descriptor)?;
        self.put_str(s.name)?;
        self.put_str(s.label)?;
        let md = s.metadata.map(serde_json::to_string).transpose().map_err(io::Error::other)?;
        self.put_str(md.as_deref())
    }

    /// The vectors (`rows` of them, `dim` values each) of one descriptor id.
    pub(crate) fn vectors<'a>(
        &mut self,
        descriptor_id: &str,
        dim: usize,
        rows: usize,
        vectors: impl Iterator<Item = (ShapeId, &'a [f32])>,
    ) -> io::Result<()> {
        if self.shapes_left != 0 {
            return Err(io::Error::other("fewer shapes than announced"));
        }
        self.put(&[1])?;
        self.put_str(Some(descriptor_id))?;
        self.put(&(dim as u32).to_le_bytes())?;
        self.put(&(rows as u64).to_le_bytes())?;
        let mut row = Vec::with_capacity(16 + 4 * dim);
        let mut written = 0usize;
        for (id, v) in vectors {
            written += 1;
            if v.len() != dim {
                return Err(io::Error::other("a row of another dimension"));
            }
            row.clear();
            row.extend_from_slice(&id.as_u128().to_le_bytes());
            for x in v {
                row.extend_from_slice(&x.to_le_bytes());
            }
            self.put(&row)?;
        }
        if written != rows {
            return Err(io::Error::other("fewer or more rows than announced"));
        }
        Ok(())
    }

    /// Ends the file with its hash, fsyncs it, renames it into place and fsyncs the
    /// directory. Returns its size.
    pub(crate) fn finish(mut self) -> io::Result<u64> {
        if self.shapes_left != 0 {
            return Err(io::Error::other("fewer shapes than announced"));
        }
        self.put(&[0])?;
        let Hashing { mut file, hasher, .. } =
            self.w.into_inner().map_err(io::IntoInnerError::into_error)?;
        file.write_all(hasher.finalize().as_bytes())?;
        file.sync_all()?;
        drop(file);
        std::fs::rename(&self.tmp, path(&self.dir))?;
        File::open(&self.dir)?.sync_all()?;
        Ok(self.bytes + 32)
    }
}

/// Why a warm start was not used (logged).
pub(crate) type Refused = String;

/// Reads the file if it is there and its seal equals `current` (taken before the store was
/// opened), and removes it. `Ok(None)`: no file. `Err(why)`: a file that cannot be used.
/// Every id of `wanted` must have its vectors in the file.
pub(crate) fn take(
    data_dir: &Path,
    current: Option<&DbSeal>,
    wanted: &BTreeSet<String>,
) -> Result<Option<Warm>, Refused> {
    // What a save interrupted by a crash left.
    remove_partial(data_dir);
    let p = path(data_dir);
    let file = match File::open(&p) {
        Ok(f) => f,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(format!("cannot open it: {e}")),
    };
    let len = file.metadata().map(|m| m.len()).unwrap_or(0);
    // One start at most: a file found is gone whatever follows (a failed removal, on a
    // read-only directory, leaves a file whose seal will not match after any write).
    let _ = std::fs::remove_file(&p);
    let current = current.ok_or("the database's files could not be read before opening")?;
    if len < 32 {
        return Err("too short".into());
    }
    let hashing = Hashing { file, hasher: blake3::Hasher::new(), at: 0, limit: len - 32 };
    let mut r = Reader { r: BufReader::with_capacity(1 << 20, hashing), left: len - 32 };
    let warm = r.read(current, wanted)?;
    if r.left != 0 {
        return Err("bytes after its last section".into());
    }
    let mut stored = [0u8; 32];
    r.r.read_exact(&mut stored).map_err(|e| format!("no hash at the end: {e}"))?;
    if stored != *r.r.get_ref().hasher.finalize().as_bytes() {
        return Err("its hash does not match its contents".into());
    }
    Ok(Some(warm))
}

struct Reader {
    r: BufReader<Hashing>,
    /// Bytes of the file not read yet: no length read from it may exceed them.
    left: u64,
}

impl Reader {
    fn bytes<const N: usize>(&mut self) -> Result<[u8; N], Refused> {
        let mut b = [0u8; N];
        self.exact(&mut b)?;
        Ok(b)
    }

    fn exact(&mut self, b: &mut [u8]) -> Result<(), Refused> {
        self.r.read_exact(b).map_err(|e| format!("cut short: {e}"))?;
        self.left = self.left.saturating_sub(b.len() as u64);
        Ok(())
    }

    fn u32(&mut self) -> Result<u32, Refused> {
        Ok(u32::from_le_bytes(self.bytes()?))
    }

    fn u64(&mut self) -> Result<u64, Refused> {
        Ok(u64::from_le_bytes(self.bytes()?))
    }

    /// A length read from the file, checked against what is left of it.
    fn len(&mut self, n: u64, unit: u64) -> Result<usize, Refused> {
        if n.saturating_mul(unit) > self.left {
            return Err(format!("an entry of {n} x {unit} bytes is longer than the file"));
        }
        usize::try_from(n).map_err(|_| "an entry too long".to_owned())
    }

    fn opt_str(&mut self) -> Result<Option<String>, Refused> {
        let n = self.u32()?;
        if n == NONE {
            return Ok(None);
        }
        let n = self.len(u64::from(n), 1)?;
        if n > MAX_STRING {
            return Err(format!("a string of {n} bytes"));
        }
        let mut b = vec![0u8; n];
        self.exact(&mut b)?;
        String::from_utf8(b).map(Some).map_err(|_| "a string that is not UTF-8".to_owned())
    }

    fn str(&mut self) -> Result<String, Refused> {
        self.opt_str()?.ok_or_else(|| "a missing string".to_owned())
    }

    fn interned(&mut self, strings: &mut Vec<String>) -> Result<u32, Refused> {
        let i = self.u32()?;
        match (i as usize).cmp(&strings.len()) {
            std::cmp::Ordering::Less => Ok(i),
            std::cmp::Ordering::Equal => {
                strings.push(self.str()?);
                Ok(i)
            }
            std::cmp::Ordering::Greater => Err("a string index out of order".into()),
        }
    }

    fn read(&mut self, current: &DbSeal, wanted: &BTreeSet<String>) -> Result<Warm, Refused> {
        if &self.bytes::<8>()? != MAGIC {
            return Err("not a warm-start file of this version".into());
        }
        let n = self.u64()?;
        let n = self.len(n, 1)?;
        let mut seal = vec![0u8; n];
        self.exact(&mut seal)?;
        match DbSeal::from_bytes(&seal) {
            Some((s, used)) if used == seal.len() && s == *current => {}
            Some(_) => return Err("the store has changed since it was written".into()),
            None => return Err("its seal is damaged".into()),
        }
        let n = self.u32()?;
        let n = self.len(u64::from(n), 4)?;
        let mut known = BTreeSet::new();
        for _ in 0..n {
            known.insert(self.str()?);
        }
        let n = self.u64()?;
        // An entry is at least 16 + 4 + 4 + 3 x 4 bytes.
        let n = self.len(n, 36)?;
        let mut strings = Vec::new();
        let mut shapes = Vec::with_capacity(n);
        for _ in 0..n {
            let id = ShapeId::from_u128(u128::from_le_bytes(self.bytes()?));
            let collection = self.interned(&mut strings)?;
            let descriptor = self.interned(&mut strings)?;
            let name = self.opt_str()?;
            let label = self.opt_str()?;
            let metadata = match self.opt_str()? {
                Some(json) => {
                    Some(serde_json::from_str(&json).map_err(|e| format!("bad metadata: {e}"))?)
                }
                None => None,
            };
            shapes.push(ShapeIn { id, collection, descriptor, name, label, metadata });
        }
        let mut vectors = HashMap::new();
        while self.bytes::<1>()? == [1] {
            let did = self.str()?;
            let dim = self.u32()? as usize;
            if dim == 0 {
                return Err("a section of dimension 0".into());
            }
            let rows = self.u64()?;
            let rows = self.len(rows, 16 + 4 * dim as u64)?;
            let keep = wanted.contains(&did);
            let mut index = FlatIndex::with_capacity(dim, if keep { rows } else { 0 });
            let mut row = vec![0u8; 16 + 4 * dim];
            let mut values = vec![0f32; dim];
            for _ in 0..rows {
                self.exact(&mut row)?;
                if !keep {
                    continue;
                }
                let (id, v) = row.split_at(16);
                let id = ShapeId::from_u128(u128::from_le_bytes(id.try_into().unwrap_or([0; 16])));
                for (x, b) in values.iter_mut().zip(v.chunks_exact(4)) {
                    *x = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                }
                index.insert(id, &values).map_err(|e| format!("a stored row: {e}"))?;
            }
            if keep {
                vectors.insert(did, index);
            }
        }
        if let Some(missing) = wanted.iter().find(|d| !vectors.contains_key(*d)) {
            return Err(format!("it holds no vectors of `{missing}`"));
        }
        Ok(Warm { known, strings, shapes, vectors })
    }
}
