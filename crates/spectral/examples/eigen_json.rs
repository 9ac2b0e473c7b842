//! Solve one mesh file and print one JSON object (the fields `scripts/bench/eigen.py`
//! reads, the shape of `tdsearch eigen --json`), plus the vector level that ran and the
//! eigenvalues' bit patterns (to compare runs bitwise).
//!
//! `cargo run --profile ci -p tdsearch-spectral --example eigen_json -- MESH --k K [--seq]
//! [--block B] [--basis M]` (`--block`, `--basis`: `EigenConfig::block_size`, `max_basis`)
//!
//! The level is the one `TDSEARCH_SIMD` (`avx512`, `avx2`, `portable`) selects, or the best
//! the CPU has.

use std::time::Instant;

use tdsearch_mesh::{read_mesh, Format, Limits};
use tdsearch_spectral::{laplace_beltrami_spectrum, simd_level, EigenConfig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let path = &args[1];
    let mut cfg = EigenConfig::with_k(100);
    let mut it = args[2..].iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--k" => cfg.k = it.next().and_then(|s| s.parse().ok()).expect("--k N"),
            "--seq" => cfg.parallel = false,
            "--block" => cfg.block_size = it.next().and_then(|s| s.parse().ok()),
            "--basis" => cfg.max_basis = it.next().and_then(|s| s.parse().ok()),
            other => panic!("unknown argument {other}"),
        }
    }
    let t0 = Instant::now();
    let bytes = std::fs::read(path).expect("read the mesh");
    let hint = path.rsplit('.').next().and_then(Format::from_extension);
    let mesh = read_mesh(&bytes, hint, &Limits::default()).expect("parse").mesh;
    let load_s = t0.elapsed().as_secs_f64();
    let s = laplace_beltrami_spectrum(&mesh, &cfg).expect("solve");
    let st = s.stats();
    let bits: Vec<String> =
        s.eigenvalues().iter().map(|x| format!("{:016x}", x.to_bits())).collect();
    let out = serde_json::json!({
        "n_vertices": mesh.n_vertices(),
        "k": cfg.k,
        "simd": simd_level().as_str(),
        "eigenvalues": s.eigenvalues(),
        "eigenvalue_bits": bits,
        "max_rel_residual": s.max_rel_residual(),
        "timings": {
            "load_s": load_s,
            "assemble_s": st.assemble_s,
            "factorize_s": st.factorize_s,
            "iterate_s": st.iterate_s,
            "op_s": st.op_s,
            "orth_s": st.orth_s,
            "rayleigh_ritz_s": st.rayleigh_ritz_s,
            "restart_s": st.restart_s,
            "verify_s": st.verify_s,
            "eigensolve_s": st.factorize_s + st.iterate_s + st.verify_s,
        },
        "solver": {
            "method": st.method.as_str(),
            "sigma": st.sigma,
            "block_size": st.block_size,
            "max_basis": st.max_basis,
            "restarts": st.restarts,
            "early_checks": st.early_checks,
            "block_solves": st.block_solves,
            "column_solves": st.column_solves,
            "factor_nnz": st.factor_nnz,
            "max_orthogonality_error": st.max_orthogonality_error,
        },
    });
    println!("{out}");
}
