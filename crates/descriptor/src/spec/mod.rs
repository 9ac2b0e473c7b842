//! Descriptor kinds, their typed parameters and their stable identifier strings.

use std::fmt::Write as _;

use tdsearch_spectral::LaplacianKind;

use crate::error::DescriptorError;

/// The length of every descriptor vector.
pub const DIM: usize = 128;

/// Which descriptor family a [`DescriptorSpec`] computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum DescriptorKind {
    /// Temperature Distribution, scale-invariant (unit area), one heat time, min-max histogram.
    Td,
    /// Temperature Distribution as the paper wrote it: original scale, `t = 0.8`, min-max.
    TdPaper,
    /// Improved TD: the area-weighted average-temperature deficit (its absolute scale kept)
    /// at `t = 0.1` of the unit-area mesh, as a trimmed quantile function, after adaptive
    /// denoising. See docs/EVALUATION.md for the study that chose it.
    TdMs,
    /// ShapeDNA (Reuter et al.): the first nonzero eigenvalues times the surface area, each
    /// divided by its index (Weyl normalisation), zero-padded to [`DIM`].
    ShapeDna,
    /// D2 shape distribution (Osada et al.): distances between random surface point pairs.
    D2,
    /// EVD (Jain and Zhang 2007): eigenvalues of a geodesic affinity matrix.
    Evd,
    /// The service default: `td-ms`'s temperature quantiles and the log-Weyl spectrum
    /// (`log(lambda_i A / (4 pi i))`, ShapeDNA's information on a scale where every
    /// eigenvalue weighs alike) of one shared eigensolve, as two blocks of one vector.
    /// docs/EVALUATION.md ("The hybrid descriptor") has the study that chose it.
    Hybrid,
}

impl DescriptorKind {
    /// Every kind, in display order.
    pub const ALL: [DescriptorKind; 7] = [
        DescriptorKind::Td,
        DescriptorKind::TdPaper,
        DescriptorKind::TdMs,
        DescriptorKind::ShapeDna,
        DescriptorKind::D2,
        DescriptorKind::Evd,
        DescriptorKind::Hybrid,
    ];

    /// The short name used on the command line and as the first part of the identifier.
    pub fn name(self) -> &'static str {
        match self {
            DescriptorKind::Td => "td",
            DescriptorKind::TdPaper => "td-paper",
            DescriptorKind::TdMs => "td-ms",
            DescriptorKind::ShapeDna => "shapedna",
            DescriptorKind::D2 => "d2",
            DescriptorKind::Evd => "evd",
            DescriptorKind::Hybrid => "hybrid",
        }
    }

    /// The kind with this short name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Whether the descriptor is computed from the Laplace-Beltrami spectrum.
    pub fn is_spectral(self) -> bool {
        matches!(
            self,
            DescriptorKind::Td
                | DescriptorKind::TdPaper
                | DescriptorKind::TdMs
                | DescriptorKind::ShapeDna
                | DescriptorKind::Hybrid
        )
    }
}

/// At which scale heat diffuses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TdScaling {
    /// The mesh is first scaled to unit total area (scale invariant).
    UnitArea,
    /// The mesh's own units (the paper; heat times then depend on the data set's units).
    Original,
}

/// Which per-vertex quantity of the heat kernel is histogrammed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TdQuantity {
    /// `AVG_t(x) = (sum_y H_t(x,y) - H_t(x,x)) / (N - 1)`, the paper's Eq. 4 (plain vertex sum).
    Avg,
    /// The average temperature with the paper's vertex sum replaced by the area integral it
    /// discretises, `AVG^A_t(x) = sum_{y != x} m_y H_t(x,y) / (A - m_x)`, expressed as its
    /// deficit below the uniform temperature `1/A` per unit area of the source cell, in units
    /// of the flat-plane kernel `1 / (4 pi t)`:
    /// `D_t(x) = 4 pi t (1/A - AVG^A_t(x)) (A - m_x) / m_x = 4 pi t (H_t(x,x) - 1/A)` (exact
    /// for the truncated spectrum of a connected mesh, since `sum_y m_y phi_i(y) = 0` for
    /// `i > 0`; zero modes are dropped on every component). Independent of the vertex
    /// density, dimensionless, and used as `log10 D_t`.
    AvgDeficit,
}

/// Weight of each vertex in the histogram.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TdWeights {
    /// Every vertex counts once (the paper).
    Vertex,
    /// Every vertex counts its lumped (Voronoi) area: independent of the triangulation density.
    Area,
}

/// How values are mapped to histogram bins.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TdRange {
    /// Per-shape minimum and maximum map to 0 and 1 (the paper).
    MinMax,
    /// Per-shape `p`-th and `(100-p)`-th weighted percentiles map to 0 and 1; outside clamps.
    Percentile(f64),
    /// The fixed interval `[lo, hi]` (same for every shape, so the absolute scale is kept);
    /// values outside clamp to the end bins.
    Fixed(f64, f64),
    /// Not a histogram: the (weighted) quantile function of the values at `n = DIM / times`
    /// evenly spaced probabilities `trim + (1 - 2 trim) (j + 1/2) / n` (the field is the
    /// trimmed mass at each end). L2 between two such vectors is the 2-Wasserstein distance
    /// between the two (trimmed) temperature distributions, up to the discretisation:
    /// robust where histogram bins are not, and the absolute scale is kept.
    Quantiles(f64),
}

/// Parameters of the TD family.
#[derive(Debug, Clone, PartialEq)]
pub struct TdSpec {
    /// Scale normalisation before diffusion.
    pub scaling: TdScaling,
    /// Number of eigenpairs of the heat kernel.
    pub k: usize,
    /// Heat times; with several, the histograms are concatenated (`DIM / times.len()` bins each).
    pub times: Vec<f64>,
    /// The histogrammed quantity.
    pub quantity: TdQuantity,
    /// Histogram weights.
    pub weights: TdWeights,
    /// Value range of the histogram (or the quantile representation).
    pub range: TdRange,
    /// Adaptive Taubin denoising before the spectrum (`None`: the mesh as given).
    pub denoise: Option<Denoise>,
}

/// When the adaptive Taubin denoising of `td-ms` runs (id part `dn=START:STOP`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Denoise {
    /// Smooth only if the first lambda|mu pair removes at least this fraction of the surface
    /// area (the surface is rough); smooth surfaces are left exactly as given.
    pub start: f64,
    /// Then keep smoothing while a pair removes at least this fraction.
    pub stop: f64,
    /// And only if the surface is rough everywhere: the 25th percentile (by edge length) of
    /// the angle between the normals of the faces at each edge is at least this many degrees
    /// (id part `dn=START:STOP:GATE`; 0 = no gate, what `dn=START:STOP` means). Noise makes
    /// every edge bend (TOSCA with the paper's noise NR 0.001 and 0.008: 13.6 to 28 degrees);
    /// coarse, flat-sided or thin web and CAD meshes lose area to smoothing too, but they
    /// have flat or gently bent edges (psb_train, shrec10, clean TOSCA: at most 11.8 degrees),
    /// and smoothing them destroys the shape the descriptor should see.
    pub gate_degrees: f64,
}

/// Parameters of ShapeDNA.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapeDnaSpec {
    /// Number of nonzero eigenvalues kept (at most [`DIM`]); the rest of the vector is zero.
    pub n: usize,
    /// Adaptive Taubin denoising before the spectrum, as `td-ms`'s (id part `dn=START:STOP`;
    /// `None`: the mesh as given). With the same setting and Laplacian as a TD spec, the two
    /// share one eigensolve.
    pub denoise: Option<Denoise>,
}

/// Parameters of the hybrid descriptor ([`DescriptorKind::Hybrid`]).
///
/// The vector is two blocks, each scaled so that its L2 distance does not depend on how many
/// numbers it has:
/// - `DIM - dna` numbers: the TD quantile function of `td` (one heat time, quantile range)
///   at `DIM - dna` probabilities, divided by `sqrt(DIM - dna)`, so the block's L2 distance is
///   the 2-Wasserstein distance between the two temperature distributions;
/// - `dna` numbers: `dna_weight * clamp(log(lambda_i A / (4 pi i)), -5, 5) / sqrt(dna)` for
///   the first `dna` nonzero eigenvalues of the same spectrum (`A` the area, 1 for the
///   unit-area shape), so the block's L2 distance is `dna_weight` times the RMS log ratio of
///   the two spectra. By Weyl's law every entry is about 0 for any surface; a missing
///   eigenvalue (a mesh with fewer vertices) is written as 0, and the clamp keeps a
///   near-zero eigenvalue of a mesh in loose pieces from swamping the distance.
#[derive(Debug, Clone, PartialEq)]
pub struct HybridSpec {
    /// The TD block (and the eigensolve: its `k`, denoising and, with the spec's Laplacian,
    /// its [`SpectrumKey`]).
    pub td: TdSpec,
    /// Eigenvalues in the spectrum block (`1..=DIM / 2`; the eigensolve computes at least
    /// `dna + 1` eigenpairs).
    pub dna: usize,
    /// Weight of the spectrum block against the TD block.
    pub dna_weight: f64,
}

/// Parameters of D2.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct D2Spec {
    /// Number of random point pairs.
    pub pairs: usize,
    /// Seed of the ChaCha8 generator.
    pub seed: u64,
}

/// Parameters of EVD.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EvdSpec {
    /// Number of farthest-point samples (the affinity matrix is `m x m`).
    pub m: usize,
}

/// Typed parameters of one descriptor kind.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum DescriptorParams {
    /// TD family ([`DescriptorKind::Td`], [`DescriptorKind::TdPaper`], [`DescriptorKind::TdMs`]).
    Td(TdSpec),
    /// [`DescriptorKind::ShapeDna`].
    ShapeDna(ShapeDnaSpec),
    /// [`DescriptorKind::D2`].
    D2(D2Spec),
    /// [`DescriptorKind::Evd`].
    Evd(EvdSpec),
    /// [`DescriptorKind::Hybrid`].
    Hybrid(HybridSpec),
}

impl DescriptorParams {
    /// The TD parameters of a TD kind, or of the hybrid's TD block; `None` for the others.
    pub fn td(&self) -> Option<&TdSpec> {
        match self {
            DescriptorParams::Td(p) => Some(p),
            DescriptorParams::Hybrid(p) => Some(&p.td),
            _ => None,
        }
    }

    /// [`DescriptorParams::td`], mutable.
    pub fn td_mut(&mut self) -> Option<&mut TdSpec> {
        match self {
            DescriptorParams::Td(p) => Some(p),
            DescriptorParams::Hybrid(p) => Some(&mut p.td),
            _ => None,
        }
    }
}

/// A descriptor kind with its exact parameters. [`DescriptorSpec::id`] is the stable string
/// stored beside every descriptor; distances are only meaningful between equal ids.
///
/// The spectral kinds also carry the Laplacian their spectrum comes from
/// ([`DescriptorSpec::laplacian`]): [`LaplacianKind::Cotan`] (cotan stiffness, Voronoi
/// mass), which every id without an `L=` part means, or [`LaplacianKind::Robust`] (the
/// tufted intrinsic Delaunay Laplacian, id part `/L=robust`, written last).
#[derive(Debug, Clone, PartialEq)]
pub struct DescriptorSpec {
    kind: DescriptorKind,
    params: DescriptorParams,
    laplacian: LaplacianKind,
}

/// Version tag of the identifier grammar and of the algorithms behind it.
const VERSION: &str = "v1";

/// Which eigensolve a spectral spec needs ([`DescriptorSpec::spectrum_key`]): the mesh it is
/// computed on (denoised or not, and how) and the Laplacian.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SpectrumKey {
    /// The denoising setting as the bits of `(start, stop, gate_degrees)`, `None` for none.
    denoise: Option<(u64, u64, u64)>,
    laplacian: LaplacianKind,
}

impl SpectrumKey {
    /// The denoising setting, if any.
    pub fn denoise(&self) -> Option<Denoise> {
        self.denoise.map(|(a, b, g)| Denoise {
            start: f64::from_bits(a),
            stop: f64::from_bits(b),
            gate_degrees: f64::from_bits(g),
        })
    }

    /// The Laplacian.
    pub fn laplacian(&self) -> LaplacianKind {
        self.laplacian
    }
}

impl Default for DescriptorSpec {
    /// The service default: the hybrid descriptor, best or near-best on every collection
    /// measured (docs/EVALUATION.md).
    fn default() -> Self {
        Self::default_for(DescriptorKind::Hybrid)
    }
}

/// `td-ms`'s parameters: the TD block of the hybrid default too.
fn td_ms_params() -> TdSpec {
    TdSpec {
        scaling: TdScaling::UnitArea,
        k: 64,
        times: vec![0.1],
        quantity: TdQuantity::AvgDeficit,
        weights: TdWeights::Area,
        range: TdRange::Quantiles(0.02),
        denoise: Some(Denoise { start: 0.05, stop: 0.005, gate_degrees: 12.0 }),
    }
}

impl DescriptorSpec {
    /// The documented default parameters of `kind`.
    pub fn default_for(kind: DescriptorKind) -> Self {
        let params = match kind {
            DescriptorKind::Td => DescriptorParams::Td(TdSpec {
                scaling: TdScaling::UnitArea,
                k: 200,
                times: vec![0.01],
                quantity: TdQuantity::Avg,
                weights: TdWeights::Vertex,
                range: TdRange::MinMax,
                denoise: None,
            }),
            DescriptorKind::TdPaper => DescriptorParams::Td(TdSpec {
                scaling: TdScaling::Original,
                k: 200,
                times: vec![0.8],
                quantity: TdQuantity::Avg,
                weights: TdWeights::Vertex,
                range: TdRange::MinMax,
                denoise: None,
            }),
            DescriptorKind::TdMs => DescriptorParams::Td(td_ms_params()),
            DescriptorKind::ShapeDna => {
                DescriptorParams::ShapeDna(ShapeDnaSpec { n: 50, denoise: None })
            }
            DescriptorKind::D2 => DescriptorParams::D2(D2Spec { pairs: 1 << 20, seed: 0 }),
            DescriptorKind::Evd => DescriptorParams::Evd(EvdSpec { m: 256 }),
            // k = 32: at t = 0.1 the heat kernel of eigenvalue 32 (about 4 pi 32 on the
            // unit-area shape) has decayed by e^-40, and the spectrum block needs 25: the same
            // FT as k = 64 on every shared set, a quarter less time in the tail.
            DescriptorKind::Hybrid => DescriptorParams::Hybrid(HybridSpec {
                td: TdSpec { k: 32, ..td_ms_params() },
                dna: 24,
                dna_weight: 0.4,
            }),
        };
        // The measured descriptors take the Laplacian that describes every mesh (robust when
        // the mesh is mostly one piece, points otherwise: docs/EVALUATION.md); the paper's TD
        // keeps the paper's cotan Laplacian.
        let laplacian = match kind {
            DescriptorKind::TdMs | DescriptorKind::ShapeDna | DescriptorKind::Hybrid => {
                LaplacianKind::Auto
            }
            _ => LaplacianKind::Cotan,
        };
        DescriptorSpec { kind, params, laplacian }
    }

    /// The Laplacian of the spectral kinds ([`LaplacianKind::Cotan`] for the others).
    pub fn laplacian(&self) -> LaplacianKind {
        self.laplacian
    }

    /// The eigensolve this spec needs, `None` for the kinds without one (D2, EVD). Specs with
    /// equal keys share one eigensolve in [`crate::compute_many`]: the TD kinds by their
    /// denoising setting and Laplacian, ShapeDNA with the undenoised TD kinds of its Laplacian.
    pub fn spectrum_key(&self) -> Option<SpectrumKey> {
        let denoise = match &self.params {
            DescriptorParams::Td(p) => p.denoise.map(Denoise::key_bits),
            DescriptorParams::ShapeDna(p) => p.denoise.map(Denoise::key_bits),
            DescriptorParams::Hybrid(p) => p.td.denoise.map(Denoise::key_bits),
            DescriptorParams::D2(_) | DescriptorParams::Evd(_) => return None,
        };
        Some(SpectrumKey { denoise, laplacian: self.laplacian })
    }

    /// The same spec with another Laplacian; only the spectral kinds
    /// ([`DescriptorKind::is_spectral`]) take one other than [`LaplacianKind::Cotan`].
    pub fn with_laplacian(mut self, laplacian: LaplacianKind) -> Result<Self, DescriptorError> {
        self.laplacian = laplacian;
        self.validate()?;
        Ok(self)
    }

    /// The kind.
    pub fn kind(&self) -> DescriptorKind {
        self.kind
    }

    /// The short name ("td", "td-paper", "td-ms", "shapedna", "d2", "evd", "hybrid").
    pub fn name(&self) -> &'static str {
        self.kind.name()
    }

    /// The typed parameters.
    pub fn params(&self) -> &DescriptorParams {
        &self.params
    }

    /// Builds a spec, checking that the parameters fit the kind and are in range.
    pub fn new(kind: DescriptorKind, params: DescriptorParams) -> Result<Self, DescriptorError> {
        let spec = DescriptorSpec { kind, params, laplacian: LaplacianKind::Cotan };
        spec.validate()?;
        Ok(spec)
    }

    fn validate(&self) -> Result<(), DescriptorError> {
        let bad = |msg: String| Err(DescriptorError::InvalidSpec(msg));
        if !self.kind.is_spectral() && self.laplacian != LaplacianKind::Cotan {
            return bad(format!(
                "descriptor {} does not use a Laplacian (L={})",
                self.kind.name(),
                self.laplacian.as_str()
            ));
        }
        match (&self.kind, &self.params) {
            (
                DescriptorKind::Td | DescriptorKind::TdPaper | DescriptorKind::TdMs,
                DescriptorParams::Td(p),
            ) => validate_td(p),
            (DescriptorKind::Hybrid, DescriptorParams::Hybrid(p)) => {
                validate_td(&p.td)?;
                if p.td.times.len() != 1 || !matches!(p.td.range, TdRange::Quantiles(_)) {
                    return bad(format!(
                        "hybrid takes one heat time and a quantile range (r=qTRIM), got t={:?} \
                         and {:?}",
                        p.td.times, p.td.range
                    ));
                }
                if p.dna == 0 || p.dna > DIM / 2 {
                    return bad(format!("hybrid dna must be in 1..={}, got {}", DIM / 2, p.dna));
                }
                if !(p.dna_weight.is_finite() && p.dna_weight >= 0.0) {
                    return bad(format!(
                        "hybrid wdna must be finite and >= 0, got {}",
                        p.dna_weight
                    ));
                }
                Ok(())
            }
            (DescriptorKind::ShapeDna, DescriptorParams::ShapeDna(p)) => {
                if p.n == 0 || p.n > DIM {
                    return bad(format!("shapedna n must be in 1..={DIM}, got {}", p.n));
                }
                validate_denoise(p.denoise)
            }
            (DescriptorKind::D2, DescriptorParams::D2(p)) => {
                if p.pairs == 0 || p.pairs > 1 << 26 {
                    return bad(format!("d2 pairs must be in 1..=2^26, got {}", p.pairs));
                }
                Ok(())
            }
            (DescriptorKind::Evd, DescriptorParams::Evd(p)) => {
                if p.m < 4 || p.m > 2048 {
                    return bad(format!("evd m must be in 4..=2048, got {}", p.m));
                }
                Ok(())
            }
            (k, p) => bad(format!("parameters {p:?} do not belong to descriptor {}", k.name())),
        }
    }

    /// The stable identifier: the name, the version, then every parameter, e.g.
    /// `td/v1/unit/t=0.01/k=200/b=128`, and last `/L=robust` for a spectral kind on the
    /// robust Laplacian (no `L=` part means the cotan Laplacian). [`DescriptorSpec::parse`]
    /// reads it back.
    pub fn id(&self) -> String {
        let mut s = format!("{}/{VERSION}", self.kind.name());
        match &self.params {
            DescriptorParams::Td(p) => write_td(&mut s, p),
            DescriptorParams::Hybrid(p) => {
                write_td(&mut s, &p.td);
                let _ = write!(s, "/dna={}/wdna={}", p.dna, fmt_f64(p.dna_weight));
            }
            DescriptorParams::ShapeDna(p) => {
                let _ = write!(s, "/n={}/b={DIM}", p.n);
                if let Some(d) = p.denoise {
                    let _ = write!(s, "/dn={}", d.id_value());
                }
            }
            DescriptorParams::D2(p) => {
                let _ = write!(s, "/pairs={}/seed={}/b={DIM}", p.pairs, p.seed);
            }
            DescriptorParams::Evd(p) => {
                let _ = write!(s, "/m={}/b={DIM}", p.m);
            }
        }
        // Written only when not the cotan Laplacian, so every id from before the choice
        // existed keeps its meaning.
        if self.laplacian != LaplacianKind::Cotan {
            let _ = write!(s, "/L={}", self.laplacian.as_str());
        }
        s
    }

    /// Parses a name (`"td"`, the kind's defaults) or an identifier as [`DescriptorSpec::id`]
    /// writes it. Parts may be left out (they keep the kind's defaults), so `td/t=0.003` works.
    /// A bare name takes every default of its kind, its Laplacian included (`auto` for `td-ms`
    /// and `shapedna`, cotan for the others). In an identifier with parts the Laplacian is
    /// cotan unless an `L=` part says otherwise (`L=cotan|robust|points|auto`): identifiers
    /// written before the `L` part existed were computed with cotan and keep that meaning.
    pub fn parse(id_or_name: &str) -> Result<Self, DescriptorError> {
        let bad = |msg: String| DescriptorError::InvalidSpec(msg);
        let s = id_or_name.trim();
        if s.len() > 512 {
            return Err(bad("descriptor identifier longer than 512 bytes".into()));
        }
        let mut parts = s.split('/');
        let name = parts.next().unwrap_or_default();
        let kind = DescriptorKind::from_name(name).ok_or_else(|| {
            let names: Vec<&str> = DescriptorKind::ALL.iter().map(|k| k.name()).collect();
            bad(format!("unknown descriptor {name:?}; expected one of {}", names.join(", ")))
        })?;
        let mut spec = Self::default_for(kind);
        if s.contains('/') {
            spec.laplacian = LaplacianKind::Cotan;
        }
        for part in parts {
            if part == VERSION {
                continue;
            }
            if part.starts_with('v') && part[1..].chars().all(|c| c.is_ascii_digit()) {
                return Err(bad(format!(
                    "unsupported descriptor version {part:?} (this build: {VERSION})"
                )));
            }
            let (key, value) = part.split_once('=').unwrap_or((part, ""));
            let num = |v: &str| -> Result<f64, DescriptorError> {
                v.parse::<f64>().map_err(|_| bad(format!("{key}: {v:?} is not a number")))
            };
            let int = |v: &str| -> Result<usize, DescriptorError> {
                v.parse::<usize>().map_err(|_| bad(format!("{key}: {v:?} is not a count")))
            };
            if let (DescriptorParams::Hybrid(p), "dna" | "wdna") = (&mut spec.params, key) {
                match key {
                    "dna" => p.dna = int(value)?,
                    _ => p.dna_weight = num(value)?,
                }
                continue;
            }
            // The TD parts, of a TD kind or of the hybrid's TD block.
            if let Some(p) = spec.params.td_mut() {
                if parse_td_part(p, key, value)? {
                    continue;
                }
            }
            match (&mut spec.params, key) {
                (_, "L") if kind.is_spectral() => {
                    spec.laplacian = LaplacianKind::parse(value).ok_or_else(|| {
                        bad(format!("L: expected cotan or robust, got {value:?}"))
                    })?;
                }
                (_, "b") => {
                    if int(value)? != DIM {
                        return Err(bad(format!("only b={DIM} bins are supported, got {value}")));
                    }
                }
                (DescriptorParams::ShapeDna(p), "dn") => p.denoise = parse_denoise(value)?,
                (DescriptorParams::ShapeDna(p), "n") => p.n = int(value)?,
                (DescriptorParams::D2(p), "pairs") => p.pairs = int(value)?,
                (DescriptorParams::D2(p), "seed") => p.seed = int(value)? as u64,
                (DescriptorParams::Evd(p), "m") => p.m = int(value)?,
                _ => return Err(bad(format!("unknown parameter {part:?} for descriptor {name}"))),
            }
        }
        spec.validate()?;
        Ok(spec)
    }
}

impl std::fmt::Display for DescriptorSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.id())
    }
}

impl std::str::FromStr for DescriptorSpec {
    type Err = DescriptorError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::parse(s)
    }
}

impl Denoise {
    fn key_bits(self) -> (u64, u64, u64) {
        (self.start.to_bits(), self.stop.to_bits(), self.gate_degrees.to_bits())
    }

    /// `START:STOP`, or `START:STOP:GATE` with a gate.
    fn id_value(&self) -> String {
        let mut v = format!("{}:{}", fmt_f64(self.start), fmt_f64(self.stop));
        if self.gate_degrees != 0.0 {
            let _ = write!(v, ":{}", fmt_f64(self.gate_degrees));
        }
        v
    }
}

/// Applies one TD id part (`unit`, `orig`, `k=`, `dn=`, `t=`, `q=`, `w=`, `r=`) to `p`;
/// `false` when `key` is not one.
fn parse_td_part(p: &mut TdSpec, key: &str, value: &str) -> Result<bool, DescriptorError> {
    let bad = |msg: String| DescriptorError::InvalidSpec(msg);
    let num = |v: &str| -> Result<f64, DescriptorError> {
        v.parse::<f64>().map_err(|_| bad(format!("{key}: {v:?} is not a number")))
    };
    match key {
        "unit" => p.scaling = TdScaling::UnitArea,
        "orig" => p.scaling = TdScaling::Original,
        "k" => {
            p.k = value.parse().map_err(|_| bad(format!("k: {value:?} is not a count")))?;
        }
        "dn" => p.denoise = parse_denoise(value)?,
        "t" => p.times = value.split(',').map(num).collect::<Result<_, _>>()?,
        "q" => {
            p.quantity = match value {
                "avg" => TdQuantity::Avg,
                "deficit" => TdQuantity::AvgDeficit,
                _ => return Err(bad(format!("q: expected avg or deficit, got {value:?}"))),
            }
        }
        "w" => {
            p.weights = match value {
                "vertex" => TdWeights::Vertex,
                "area" => TdWeights::Area,
                _ => return Err(bad(format!("w: expected vertex or area, got {value:?}"))),
            }
        }
        "r" => {
            p.range = if value == "minmax" {
                TdRange::MinMax
            } else if let Some(q) = value.strip_prefix('q') {
                TdRange::Quantiles(num(q)?)
            } else if let Some(q) = value.strip_prefix('p') {
                TdRange::Percentile(num(q)?)
            } else if let Some((lo, hi)) = value.split_once(':') {
                TdRange::Fixed(num(lo)?, num(hi)?)
            } else {
                return Err(bad(format!("r: expected minmax, pQ, qTRIM or LO:HI, got {value:?}")));
            }
        }
        _ => return Ok(false),
    }
    Ok(true)
}

/// A `dn=` value: `none`, `E` (start = stop), `START:STOP` or `START:STOP:GATE`.
fn parse_denoise(value: &str) -> Result<Option<Denoise>, DescriptorError> {
    let bad = |msg: String| DescriptorError::InvalidSpec(msg);
    if value == "none" {
        return Ok(None);
    }
    let v: Vec<f64> = value
        .split(':')
        .map(|v| v.parse::<f64>().map_err(|_| bad(format!("dn: {v:?} is not a number"))))
        .collect::<Result<_, _>>()?;
    match v[..] {
        [e] => Ok(Some(Denoise { start: e, stop: e, gate_degrees: 0.0 })),
        [start, stop] => Ok(Some(Denoise { start, stop, gate_degrees: 0.0 })),
        [start, stop, gate_degrees] => Ok(Some(Denoise { start, stop, gate_degrees })),
        _ => Err(bad(format!("dn: expected START:STOP[:GATE], got {value:?}"))),
    }
}

/// The TD parts of an id (`/unit/t=.../k=.../b=128...`), after the name and version.
fn write_td(s: &mut String, p: &TdSpec) {
    s.push_str(match p.scaling {
        TdScaling::UnitArea => "/unit",
        TdScaling::Original => "/orig",
    });
    let times: Vec<String> = p.times.iter().map(|t| fmt_f64(*t)).collect();
    let _ = write!(s, "/t={}/k={}/b={DIM}", times.join(","), p.k);
    if p.quantity == TdQuantity::AvgDeficit {
        s.push_str("/q=deficit");
    }
    if p.weights == TdWeights::Area {
        s.push_str("/w=area");
    }
    if let Some(d) = p.denoise {
        let _ = write!(s, "/dn={}", d.id_value());
    }
    match p.range {
        TdRange::MinMax => {}
        TdRange::Percentile(q) => {
            let _ = write!(s, "/r=p{}", fmt_f64(q));
        }
        TdRange::Fixed(lo, hi) => {
            let _ = write!(s, "/r={}:{}", fmt_f64(lo), fmt_f64(hi));
        }
        TdRange::Quantiles(q) => {
            let _ = write!(s, "/r=q{}", fmt_f64(q));
        }
    }
}

/// The TD parameters in range: `k`, 1 to 16 positive heat times, a valid range, denoising.
fn validate_td(p: &TdSpec) -> Result<(), DescriptorError> {
    let bad = |msg: String| Err(DescriptorError::InvalidSpec(msg));
    if p.k < 2 || p.k > 2000 {
        return bad(format!("k must be in 2..=2000, got {}", p.k));
    }
    if p.times.is_empty() || p.times.len() > 16 {
        return bad(format!("between 1 and 16 heat times are needed, got {}", p.times.len()));
    }
    if let Some(t) = p.times.iter().find(|t| !(t.is_finite() && **t > 0.0)) {
        return bad(format!("heat times must be positive and finite, got {t}"));
    }
    match p.range {
        TdRange::MinMax => {}
        TdRange::Percentile(q) if (0.0..50.0).contains(&q) => {}
        TdRange::Fixed(lo, hi) if lo.is_finite() && hi.is_finite() && lo < hi => {}
        TdRange::Quantiles(q) if (0.0..0.5).contains(&q) => {}
        r => return bad(format!("invalid histogram range {r:?}")),
    }
    validate_denoise(p.denoise)
}

/// Denoising thresholds in (0, 1) with `stop <= start`, a gate in [0, 90) degrees.
fn validate_denoise(d: Option<Denoise>) -> Result<(), DescriptorError> {
    let ok = |e: f64| e > 0.0 && e < 1.0;
    match d {
        Some(d)
            if !(ok(d.start)
                && ok(d.stop)
                && d.stop <= d.start
                && (0.0..90.0).contains(&d.gate_degrees)) =>
        {
            Err(DescriptorError::InvalidSpec(format!(
                "denoise thresholds must be in (0, 1) with stop <= start and the gate in [0, 90) \
                 degrees, got {d:?}"
            )))
        }
        _ => Ok(()),
    }
}

/// Shortest decimal that reads back to the same `f64` (Rust's `Display` for floats).
fn fmt_f64(x: f64) -> String {
    format!("{x}")
}

#[cfg(test)]
mod tests;
