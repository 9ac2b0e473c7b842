//! Node transforms: glTF's column-major 4x4 matrices (`m[4 * col + row]`), a node's local
//! matrix from its TRS properties, products, and points mapped by the affine part.

use crate::error::{err, MeshError};

pub(super) type Mat4 = [f64; 16];

pub(super) const IDENTITY: Mat4 = [
    1.0, 0.0, 0.0, 0.0, //
    0.0, 1.0, 0.0, 0.0, //
    0.0, 0.0, 1.0, 0.0, //
    0.0, 0.0, 0.0, 1.0,
];

/// A buffer's bytes, or the error reading through it gives.
/// A node's local matrix: `matrix`, else translation * rotation * scale.
pub(super) fn local_matrix(node: &gltf::json::Node, n: usize) -> Result<Mat4, MeshError> {
    if let Some(m) = node.matrix {
        return Ok(m.map(f64::from));
    }
    let t = node.translation.unwrap_or([0.0; 3]).map(f64::from);
    let s = node.scale.unwrap_or([1.0; 3]).map(f64::from);
    let [x, y, z, w] = node.rotation.map_or([0.0, 0.0, 0.0, 1.0], |q| q.0).map(f64::from);
    let norm = (x * x + y * y + z * z + w * w).sqrt();
    if !(norm.is_finite() && norm > 0.0) {
        return Err(err!(Syntax, "glTF: node {n}'s rotation is not a usable quaternion"));
    }
    let (x, y, z, w) = (x / norm, y / norm, z / norm, w / norm);
    let r = [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + z * w), 2.0 * (x * z - y * w)],
        [2.0 * (x * y - z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + x * w)],
        [2.0 * (x * z + y * w), 2.0 * (y * z - x * w), 1.0 - 2.0 * (x * x + y * y)],
    ];
    let mut m = IDENTITY;
    for col in 0..3 {
        for row in 0..3 {
            m[4 * col + row] = r[col][row] * s[col];
        }
    }
    m[12..15].copy_from_slice(&t);
    Ok(m)
}

pub(super) fn mul(a: &Mat4, b: &Mat4) -> Mat4 {
    if *a == IDENTITY {
        return *b;
    }
    if *b == IDENTITY {
        return *a;
    }
    let mut c = [0.0; 16];
    for col in 0..4 {
        for row in 0..4 {
            c[4 * col + row] = (0..4).map(|k| a[4 * k + row] * b[4 * col + k]).sum();
        }
    }
    c
}

/// `m` applied to the point `p` (the affine part; the bottom row is taken as `0 0 0 1`).
pub(super) fn apply(m: &Mat4, p: [f64; 3]) -> [f64; 3] {
    if *m == IDENTITY {
        return p;
    }
    [0, 1, 2].map(|r| m[r] * p[0] + m[4 + r] * p[1] + m[8 + r] * p[2] + m[12 + r])
}

/// The determinant of the upper-left 3x3 block.
pub(super) fn det3(m: &Mat4) -> f64 {
    let a = |r: usize, c: usize| m[4 * c + r];
    a(0, 0) * (a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1))
        - a(0, 1) * (a(1, 0) * a(2, 2) - a(1, 2) * a(2, 0))
        + a(0, 2) * (a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0))
}
