//! Mesh file formats and their detection from bytes, file extensions and MIME types.

/// A mesh file format this crate reads and writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Format {
    /// Stanford PLY: ASCII, binary little endian or binary big endian.
    Ply,
    /// Object File Format (Geomview/Princeton), ASCII, with the `C`/`N`/`ST` variants.
    Off,
    /// Wavefront OBJ, geometry statements `v` and `f` only.
    Obj,
    /// STL (stereolithography), binary or ASCII: a triangle soup, welded on reading.
    Stl,
    /// glTF 2.0 JSON (`.gltf`), with its buffers embedded as `data:` URIs.
    Gltf,
    /// Binary glTF 2.0 (`.glb`): the JSON chunk and the embedded `BIN` chunk.
    Glb,
}

impl Format {
    /// All formats, in detection order.
    pub const ALL: [Format; 6] =
        [Format::Ply, Format::Off, Format::Obj, Format::Stl, Format::Gltf, Format::Glb];

    /// The lower-case name, which is also the usual file extension: `"ply"`, `"off"`, `"obj"`,
    /// `"stl"`, `"gltf"`, `"glb"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Format::Ply => "ply",
            Format::Off => "off",
            Format::Obj => "obj",
            Format::Stl => "stl",
            Format::Gltf => "gltf",
            Format::Glb => "glb",
        }
    }

    /// The format of a file extension or name (`"ply"`, `".PLY"`, `"bunny.ply"`), if known.
    pub fn from_extension(ext: &str) -> Option<Format> {
        let ext = ext.rsplit('.').next().unwrap_or(ext).trim();
        Format::ALL.into_iter().find(|f| f.as_str().eq_ignore_ascii_case(ext))
    }

    /// The format of a MIME type, if known: `model/stl`, `application/sla`, `model/obj`,
    /// `text/plain` is not enough (`None`); `application/x-ply`, `model/x-ply`, `model/ply`,
    /// `application/off`, `model/off`, `model/gltf+json`, `model/gltf-binary`, ... Parameters
    /// (`; charset=...`) are ignored.
    pub fn from_mime(mime: &str) -> Option<Format> {
        let essence = mime.split(';').next().unwrap_or("").trim().to_ascii_lowercase();
        let sub = essence.split('/').nth(1)?;
        let sub = sub.strip_prefix("x-").unwrap_or(sub);
        let sub = sub.strip_prefix("vnd.").unwrap_or(sub);
        match sub {
            "ply" | "stanford-ply" => Some(Format::Ply),
            "off" | "geomview-off" => Some(Format::Off),
            "obj" | "wavefront-obj" | "tgif" => Some(Format::Obj),
            "stl" | "sla" | "ms-pki.stl" => Some(Format::Stl),
            "gltf+json" | "gltf" => Some(Format::Gltf),
            "gltf-binary" | "glb" => Some(Format::Glb),
            _ => None,
        }
    }

    /// Guesses the format from the content alone, or `None` if nothing matches:
    /// - PLY: starts with the line `ply`;
    /// - GLB: starts with the magic `glTF` and the version 2;
    /// - binary STL: exactly `84 + 50 n` bytes long, `n` being the count at byte 80 (checked
    ///   first, since binary STL headers often begin with `solid` too);
    /// - ASCII STL: starts with `solid`;
    /// - glTF JSON: starts with `{` (after blanks) and has an `"asset"` key somewhere;
    /// - OFF: the first line that is not blank or a `#` comment starts with `OFF`, `COFF`,
    ///   `NOFF`, `STOFF`, `CNOFF`, `4OFF`, `nOFF`, ..., possibly with the first count glued
    ///   to it (`OFF1234 5678 0`, as ModelNet writes);
    /// - OBJ: the first such line starts with an OBJ statement (`v`, `vt`, `vn`, `f`, `o`, `g`,
    ///   `s`, `mtllib`, `usemtl`, ...).
    pub fn detect(bytes: &[u8]) -> Option<Format> {
        let start = skip_bom(bytes);
        if start.starts_with(b"ply\n") || start.starts_with(b"ply\r\n") || start == b"ply" {
            return Some(Format::Ply);
        }
        if is_glb(bytes) {
            return Some(Format::Glb);
        }
        if binary_stl_size_matches(bytes) {
            return Some(Format::Stl);
        }
        let text = trim_ascii_start(start);
        if text.starts_with(b"solid") {
            return Some(Format::Stl);
        }
        if text.starts_with(b"{") && text.windows(7).any(|w| w == b"\"asset\"") {
            return Some(Format::Gltf);
        }
        let first = first_content_token(start)?;
        if split_off_keyword(first).is_some() {
            return Some(Format::Off);
        }
        const OBJ: [&[u8]; 16] = [
            b"v", b"vt", b"vn", b"vp", b"f", b"l", b"p", b"o", b"g", b"s", b"mtllib", b"usemtl",
            b"cstype", b"deg", b"curv", b"surf",
        ];
        if OBJ.contains(&first) {
            return Some(Format::Obj);
        }
        None
    }
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

fn skip_bom(b: &[u8]) -> &[u8] {
    b.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(b)
}

fn trim_ascii_start(b: &[u8]) -> &[u8] {
    let n = b.iter().take_while(|c| c.is_ascii_whitespace()).count();
    &b[n..]
}

/// True if `bytes` is a binary STL by size: `84 + 50 * count`.
pub(crate) fn binary_stl_size_matches(bytes: &[u8]) -> bool {
    if bytes.len() < 84 {
        return false;
    }
    let count = u64::from(u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]));
    84 + 50 * count == bytes.len() as u64
}

/// True if `bytes` starts with a GLB header: the magic `glTF` and version 2.
pub(crate) fn is_glb(bytes: &[u8]) -> bool {
    bytes.len() >= 8 && bytes.starts_with(b"glTF") && bytes[4..8] == 2u32.to_le_bytes()
}

/// Splits a token that starts with the OFF header keyword, `[ST][C][N][4][n]OFF` (any order
/// of the prefixes), into the keyword and what is glued after it: nothing, or the digits of
/// the first count (`OFF3514` in ModelNet's `OFF3514 3546 0`). `None` if the token is not
/// such a keyword.
pub(crate) fn split_off_keyword(tok: &[u8]) -> Option<(&[u8], &[u8])> {
    let at = tok.windows(3).position(|w| w == b"OFF")?;
    let (keyword, glued) = tok.split_at(at + 3);
    let prefix = &keyword[..at];
    let prefix = prefix.strip_prefix(b"ST").unwrap_or(prefix);
    let prefix_ok = prefix.iter().all(|c| matches!(c, b'C' | b'N' | b'4' | b'n'));
    (prefix_ok && glued.iter().all(u8::is_ascii_digit)).then_some((keyword, glued))
}

/// The first whitespace-delimited token of the first line that is neither blank nor a `#`
/// comment, looking at no more than the first 64 KiB.
fn first_content_token(bytes: &[u8]) -> Option<&[u8]> {
    let head = &bytes[..bytes.len().min(65_536)];
    for line in head.split(|&c| c == b'\n') {
        let line = trim_ascii_start(line);
        if line.is_empty() || line[0] == b'#' {
            continue;
        }
        let end =
            line.iter().position(|c| c.is_ascii_whitespace() || *c == b'#').unwrap_or(line.len());
        return Some(&line[..end]);
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detects_each_format() {
        assert_eq!(Format::detect(b"ply\nformat ascii 1.0\n"), Some(Format::Ply));
        assert_eq!(Format::detect(b"# c\n\nOFF\n3 1 0\n"), Some(Format::Off));
        assert_eq!(Format::detect(b"COFF 3 1 0\n"), Some(Format::Off));
        assert_eq!(Format::detect(b"STNOFF\n"), Some(Format::Off));
        assert_eq!(Format::detect(b"# made by hand\nv 0 0 0\n"), Some(Format::Obj));
        assert_eq!(Format::detect(b"o cube\nv 0 0 0\n"), Some(Format::Obj));
        assert_eq!(Format::detect(b"solid x\nfacet normal 0 0 1\n"), Some(Format::Stl));
        let mut stl = vec![0u8; 84 + 50];
        stl[..5].copy_from_slice(b"solid");
        stl[80] = 1;
        assert_eq!(Format::detect(&stl), Some(Format::Stl));
        assert_eq!(Format::detect(b"hello world"), None);
        assert_eq!(Format::detect(b""), None);
        assert_eq!(Format::detect(b"OFFICE 1 2"), None);
        assert_eq!(Format::detect(b"OFF3514 3546 0\n"), Some(Format::Off));
        assert_eq!(Format::detect(b"COFF12 1 0\n"), Some(Format::Off));
        assert_eq!(Format::detect(b"OFF12x 1 0\n"), None);
        assert_eq!(Format::detect(b"glTF\x02\0\0\0\x0c\0\0\0"), Some(Format::Glb));
        assert_eq!(Format::detect(b"glTF\x01\0\0\0"), None);
        assert_eq!(Format::detect(b" {\"asset\": {\"version\": \"2.0\"}}"), Some(Format::Gltf));
        assert_eq!(Format::detect(b"{\"nothing\": 1}"), None);
        assert_eq!(Format::detect(b"\xEF\xBB\xBFply\n"), Some(Format::Ply));
    }

    #[test]
    fn extensions_and_mime_types() {
        assert_eq!(Format::from_extension("PLY"), Some(Format::Ply));
        assert_eq!(Format::from_extension(".off"), Some(Format::Off));
        assert_eq!(Format::from_extension("a.b.obj"), Some(Format::Obj));
        assert_eq!(Format::from_extension("gz"), None);
        assert_eq!(Format::from_mime("model/stl"), Some(Format::Stl));
        assert_eq!(Format::from_mime("application/sla"), Some(Format::Stl));
        assert_eq!(Format::from_mime("application/x-ply; charset=binary"), Some(Format::Ply));
        assert_eq!(Format::from_mime("model/obj"), Some(Format::Obj));
        assert_eq!(Format::from_mime("text/plain"), None);
        assert_eq!(Format::from_mime("model/gltf+json"), Some(Format::Gltf));
        assert_eq!(Format::from_mime("model/gltf-binary"), Some(Format::Glb));
        assert_eq!(Format::from_extension("scene.GLB"), Some(Format::Glb));
        for f in Format::ALL {
            assert_eq!(Format::from_extension(f.as_str()), Some(f));
        }
    }
}
