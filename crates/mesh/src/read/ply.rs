//! PLY reader on `ply-rs-bw`: ASCII, binary little and big endian, parsed straight into
//! typed structs (never `DefaultElement`, which costs about 34 times the file size). Vertex
//! `x`, `y`, `z` of any scalar type; faces from a `vertex_indices` (or `vertex_index`) list of
//! any integer type, polygons fan-triangulated; other properties and elements are skipped. A
//! file without a `face` element is a point cloud (no faces).

use ply_rs_bw::parser::{ParseError, Parser, Reader};
use ply_rs_bw::ply::{
    ElementDef, Encoding, PropertyAccess, PropertyAccessResult, PropertyType, ScalarType,
};

use super::{capped_capacity, Limits, RawMesh};
use crate::error::{err, MeshError, MeshErrorKind};

/// One vertex: only the position is kept.
struct Vertex([f64; 3]);

impl Vertex {
    fn set(&mut self, name: &str, v: f64) -> PropertyAccessResult {
        let d = match name {
            "x" => 0,
            "y" => 1,
            "z" => 2,
            _ => return PropertyAccessResult::Ignored,
        };
        self.0[d] = v;
        PropertyAccessResult::Set
    }
}

impl PropertyAccess for Vertex {
    fn new() -> Self {
        Vertex([0.0; 3])
    }
    fn set_char(&mut self, n: &str, v: i8) -> PropertyAccessResult {
        self.set(n, v.into())
    }
    fn set_uchar(&mut self, n: &str, v: u8) -> PropertyAccessResult {
        self.set(n, v.into())
    }
    fn set_short(&mut self, n: &str, v: i16) -> PropertyAccessResult {
        self.set(n, v.into())
    }
    fn set_ushort(&mut self, n: &str, v: u16) -> PropertyAccessResult {
        self.set(n, v.into())
    }
    fn set_int(&mut self, n: &str, v: i32) -> PropertyAccessResult {
        self.set(n, v.into())
    }
    fn set_uint(&mut self, n: &str, v: u32) -> PropertyAccessResult {
        self.set(n, v.into())
    }
    fn set_float(&mut self, n: &str, v: f32) -> PropertyAccessResult {
        self.set(n, v.into())
    }
    fn set_double(&mut self, n: &str, v: f64) -> PropertyAccessResult {
        self.set(n, v)
    }
}

/// One face: a triangle inline, longer polygons boxed, and the first negative index seen
/// (0 if none; a negative index is never 0).
struct Face {
    tri: [u32; 3],
    len: u32,
    rest: Option<Box<[u32]>>,
    negative: i32,
}

impl Face {
    fn is_index_list(name: &str) -> bool {
        name == "vertex_indices" || name == "vertex_index"
    }

    fn set_list<T: Copy + Into<i64>>(&mut self, name: &str, v: &[T]) -> PropertyAccessResult {
        if !Self::is_index_list(name) {
            return PropertyAccessResult::Ignored;
        }
        self.len = v.len().min(u32::MAX as usize) as u32;
        self.negative = 0;
        let conv = |x: T| -> u32 {
            let x: i64 = x.into();
            // Negative values are reported through `negative`; the placeholder is out of range.
            if x < 0 {
                u32::MAX
            } else {
                x as u32
            }
        };
        if let Some(x) = v.iter().map(|&x| x.into()).find(|&x: &i64| x < 0) {
            self.negative = i32::try_from(x).unwrap_or(i32::MIN);
        }
        if v.len() <= 3 {
            for (slot, &x) in self.tri.iter_mut().zip(v) {
                *slot = conv(x);
            }
            self.rest = None;
        } else {
            self.rest = Some(v.iter().map(|&x| conv(x)).collect());
        }
        PropertyAccessResult::Set
    }

    fn corners(&self) -> &[u32] {
        match &self.rest {
            Some(r) => r,
            None => &self.tri[..self.len as usize],
        }
    }
}

impl PropertyAccess for Face {
    fn new() -> Self {
        Face { tri: [0; 3], len: 0, rest: None, negative: 0 }
    }
    fn set_list_char(&mut self, n: &str, v: Vec<i8>) -> PropertyAccessResult {
        self.set_list(n, &v)
    }
    fn set_list_uchar(&mut self, n: &str, v: Vec<u8>) -> PropertyAccessResult {
        self.set_list(n, &v)
    }
    fn set_list_short(&mut self, n: &str, v: Vec<i16>) -> PropertyAccessResult {
        self.set_list(n, &v)
    }
    fn set_list_ushort(&mut self, n: &str, v: Vec<u16>) -> PropertyAccessResult {
        self.set_list(n, &v)
    }
    fn set_list_int(&mut self, n: &str, v: Vec<i32>) -> PropertyAccessResult {
        self.set_list(n, &v)
    }
    fn set_list_uint(&mut self, n: &str, v: Vec<u32>) -> PropertyAccessResult {
        self.set_list(n, &v)
    }
    fn set_list_float(&mut self, n: &str, _: Vec<f32>) -> PropertyAccessResult {
        if Self::is_index_list(n) {
            PropertyAccessResult::UnsupportedType
        } else {
            PropertyAccessResult::Ignored
        }
    }
    fn set_list_double(&mut self, n: &str, _: Vec<f64>) -> PropertyAccessResult {
        self.set_list_float(n, Vec::new())
    }
}

/// Any other element: every property ignored (a zero-sized type, so a `Vec` of them costs
/// nothing).
struct Skip;

impl PropertyAccess for Skip {
    fn new() -> Self {
        Skip
    }
}

fn scalar_size(t: &ScalarType) -> usize {
    match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    }
}

/// The fewest payload bytes one element can take.
fn min_element_bytes(e: &ElementDef, encoding: Encoding) -> usize {
    match encoding {
        // Every property is at least one character plus a separator or the line end.
        Encoding::Ascii => 2 * e.properties.len(),
        _ => e
            .properties
            .values()
            .map(|p| match &p.data_type {
                PropertyType::Scalar(t) => scalar_size(t),
                PropertyType::List(c, _) => scalar_size(c),
            })
            .sum(),
    }
}

fn convert(e: &ParseError) -> MeshError {
    let kind = match e.kind() {
        std::io::ErrorKind::UnexpectedEof => MeshErrorKind::Truncated,
        std::io::ErrorKind::InvalidData if e.to_string().contains("unsupported") => {
            MeshErrorKind::Unsupported
        }
        _ => MeshErrorKind::Syntax,
    };
    // ply-rs messages quote whole lines; keep the message short and on one line.
    let text = e.to_string();
    let text = text
        .strip_prefix("Line ")
        .and_then(|t| t.split_once(": "))
        .map_or(text.as_str(), |(_, m)| m);
    let mut msg: String =
        text.split_whitespace().collect::<Vec<_>>().join(" ").chars().take(300).collect();
    if msg.len() >= 300 {
        msg.push_str("...");
    }
    let msg = format!("PLY: {msg}");
    match e.line() {
        Some(l) => MeshError::at_line(kind, l, msg),
        None => MeshError::new(kind, msg),
    }
}

pub(crate) fn read(bytes: &[u8], limits: &Limits) -> Result<RawMesh, MeshError> {
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let mut reader = Reader::new(bytes);
    let header = Parser::<Skip>::new().read_header(&mut reader).map_err(|e| convert(&e))?;
    let payload_len = reader.get_ref().len();
    let header_lines = bytes[..bytes.len() - payload_len].iter().filter(|&&c| c == b'\n').count();
    let ascii = header.encoding == Encoding::Ascii;

    let vdef = header
        .elements
        .get("vertex")
        .ok_or_else(|| err!(Empty, "PLY: the file has no 'vertex' element"))?;
    for axis in ["x", "y", "z"] {
        match vdef.properties.get(axis).map(|p| &p.data_type) {
            Some(PropertyType::Scalar(_)) => {}
            Some(PropertyType::List(..)) => {
                return Err(err!(Unsupported, "PLY: vertex property '{axis}' is a list"))
            }
            None => {
                return Err(err!(Unsupported, "PLY: the vertex element has no '{axis}' property"))
            }
        }
    }
    // No `face` element: a point cloud (the caller decides whether that is acceptable).
    let fdef = header.elements.get("face");
    if let Some(fdef) = fdef {
        match fdef.properties.values().find(|p| Face::is_index_list(&p.name)).map(|p| &p.data_type)
        {
            Some(PropertyType::List(_, ScalarType::Float | ScalarType::Double)) => {
                return Err(err!(Unsupported, "PLY: face vertex indices are floating point"));
            }
            Some(PropertyType::List(..)) => {}
            Some(PropertyType::Scalar(_)) => {
                return Err(err!(Unsupported, "PLY: face 'vertex_indices' is not a list"))
            }
            None => {
                return Err(err!(Unsupported, "PLY: the face element has no 'vertex_indices' list"))
            }
        }
    }
    limits.check_vertices(vdef.count as u64)?;
    limits.check_faces(fdef.map_or(0, |f| f.count) as u64)?;
    // Every element must fit in what is left of the file before anything is read.
    let mut needed: u128 = 0;
    for e in header.elements.values() {
        let min = min_element_bytes(e, header.encoding);
        if min == 0 && e.count > 0 {
            return Err(err!(
                Unsupported,
                "PLY: element '{}' has no properties but a count of {}",
                e.name,
                e.count
            ));
        }
        needed += e.count as u128 * min as u128;
    }
    if needed > payload_len as u128 {
        return Err(err!(
            Truncated,
            "PLY: the header declares at least {needed} bytes of data but only {payload_len} follow it"
        ));
    }

    let mut positions: Vec<[f64; 3]> = Vec::new();
    let mut faces: Vec<Face> = Vec::new();
    let (mut vertex_line, mut face_line, mut line) = (0, 0, header_lines + 1);
    for e in header.elements.values() {
        match e.name.as_str() {
            "vertex" => {
                vertex_line = line;
                let v = Parser::<Vertex>::new()
                    .read_payload_for_element(&mut reader, e, &header)
                    .map_err(|e| convert(&e))?;
                positions = v.into_iter().map(|v| v.0).collect();
            }
            "face" => {
                face_line = line;
                faces = Parser::<Face>::new()
                    .read_payload_for_element(&mut reader, e, &header)
                    .map_err(|e| convert(&e))?;
            }
            _ => {
                Parser::<Skip>::new()
                    .read_payload_for_element(&mut reader, e, &header)
                    .map_err(|e| convert(&e))?;
            }
        }
        line += e.count;
    }
    let at = |base: usize, k: usize, e: MeshError| if ascii { e.or_line(base + k) } else { e };

    let nv = positions.len();
    for (v, p) in positions.iter().enumerate() {
        if !p.iter().all(|c| c.is_finite()) {
            let e = err!(
                NonFinite,
                "vertex {v} has a non-finite coordinate ({} {} {})",
                p[0],
                p[1],
                p[2]
            );
            return Err(at(vertex_line, v, e));
        }
    }
    let mut raw = RawMesh {
        positions,
        faces: Vec::with_capacity(capped_capacity(faces.len() as u64, bytes.len(), 1)),
        ..Default::default()
    };
    for (k, f) in faces.iter().enumerate() {
        if f.negative != 0 {
            let e = err!(
                IndexOutOfRange,
                "face {k} references vertex {} but the mesh has {nv} vertices",
                f.negative
            );
            return Err(at(face_line, k, e));
        }
        let c = f.corners();
        if c.len() < 3 {
            let e = err!(Syntax, "face {k} has {} vertices; at least 3 are needed", c.len());
            return Err(at(face_line, k, e));
        }
        if let Some(&i) = c.iter().find(|&&i| i as usize >= nv) {
            let e = err!(
                IndexOutOfRange,
                "face {k} references vertex {i} but the mesh has {nv} vertices"
            );
            return Err(at(face_line, k, e));
        }
        raw.push_polygon(c, limits).map_err(|e| at(face_line, k, e))?;
    }
    Ok(raw)
}
