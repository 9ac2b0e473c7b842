//! Descriptor ids: parsing, formatting and their round trip.
use super::*;

#[test]
fn ids_round_trip_for_every_kind() {
    for kind in DescriptorKind::ALL {
        let spec = DescriptorSpec::default_for(kind);
        let id = spec.id();
        assert!(id.starts_with(&format!("{}/v1", kind.name())), "{id}");
        assert_eq!(DescriptorSpec::parse(&id).unwrap(), spec, "{id}");
        assert_eq!(DescriptorSpec::parse(kind.name()).unwrap(), spec);
    }
}

#[test]
fn td_id_is_the_documented_string() {
    assert_eq!(
        DescriptorSpec::default_for(DescriptorKind::Td).id(),
        "td/v1/unit/t=0.01/k=200/b=128"
    );
    assert_eq!(
        DescriptorSpec::default_for(DescriptorKind::TdPaper).id(),
        "td-paper/v1/orig/t=0.8/k=200/b=128"
    );
}

/// The defaults' Laplacians, and what an id without an `L` part means: the default id of
/// `td-ms` says `L=auto`; the same id without it, as written before the `L` part existed, is
/// the cotan descriptor it always was; a bare name takes the kind's default.
#[test]
fn default_laplacians_and_ids_without_an_l_part() {
    let ms = DescriptorSpec::default_for(DescriptorKind::TdMs);
    assert_eq!(ms.laplacian(), LaplacianKind::Auto);
    // The service default: td-ms's TD block and the log-Weyl spectrum of the same eigensolve.
    let hybrid = DescriptorSpec::default();
    assert_eq!(
        hybrid.id(),
        "hybrid/v1/unit/t=0.1/k=32/b=128/q=deficit/w=area/dn=0.05:0.005:12/r=q0.02/dna=24/\
         wdna=0.4/L=auto"
    );
    assert_eq!(hybrid.spectrum_key(), ms.spectrum_key());
    assert_eq!(
        DescriptorSpec::parse("hybrid/dna=16/wdna=0.5/t=0.05").unwrap().id(),
        "hybrid/v1/unit/t=0.05/k=32/b=128/q=deficit/w=area/dn=0.05:0.005:12/r=q0.02/dna=16/\
         wdna=0.5"
    );
    for bad in [
        "hybrid/dna=0",
        "hybrid/dna=65",
        "hybrid/wdna=-1",
        "hybrid/t=0.1,0.2",
        "hybrid/r=minmax",
        "td-ms/dna=3",
    ] {
        assert!(DescriptorSpec::parse(bad).is_err(), "{bad}");
    }
    assert_eq!(
        ms.id(),
        "td-ms/v1/unit/t=0.1/k=64/b=128/q=deficit/w=area/dn=0.05:0.005:12/r=q0.02/L=auto"
    );
    // The session-4 default (no denoising gate) keeps its meaning: a different descriptor.
    let ungated = DescriptorSpec::parse(
        "td-ms/v1/unit/t=0.1/k=64/b=128/q=deficit/w=area/dn=0.05:0.005/r=q0.02/L=auto",
    )
    .unwrap();
    let DescriptorParams::Td(p) = ungated.params() else { panic!("not td") };
    assert_eq!(p.denoise.map(|d| d.gate_degrees), Some(0.0));
    assert_ne!(ungated, ms);
    assert_ne!(ungated.spectrum_key(), ms.spectrum_key());
    assert_eq!(DescriptorSpec::parse(&ungated.id()).unwrap(), ungated);
    assert!(DescriptorSpec::parse("td-ms/dn=0.05:0.005:95").is_err());
    assert!(DescriptorSpec::parse("td-ms/dn=0.05:0.005:1:2").is_err());
    // ShapeDNA takes a denoising setting too, and then shares td-ms's eigensolve.
    let dna = DescriptorSpec::parse("shapedna/dn=0.05:0.005:12/L=auto").unwrap();
    assert_eq!(dna.id(), "shapedna/v1/n=50/b=128/dn=0.05:0.005:12/L=auto");
    assert_eq!(dna.spectrum_key(), ms.spectrum_key());
    let old = DescriptorSpec::parse(
        "td-ms/v1/unit/t=0.1/k=64/b=128/q=deficit/w=area/dn=0.05:0.005/r=q0.02",
    )
    .unwrap();
    assert_eq!(old.laplacian(), LaplacianKind::Cotan);
    assert_eq!(DescriptorSpec::parse("td-ms").unwrap(), ms);
    assert_eq!(DescriptorSpec::parse("shapedna").unwrap().laplacian(), LaplacianKind::Auto);
    assert_eq!(DescriptorSpec::parse("td-ms/t=0.2").unwrap().laplacian(), LaplacianKind::Cotan);
    for kind in [DescriptorKind::Td, DescriptorKind::TdPaper] {
        assert_eq!(DescriptorSpec::default_for(kind).laplacian(), LaplacianKind::Cotan);
    }
}

#[test]
fn partial_ids_override_defaults() {
    let s = DescriptorSpec::parse("td/t=0.003,0.03/w=area/r=p1").unwrap();
    let DescriptorParams::Td(p) = s.params() else { panic!("not td") };
    assert_eq!(p.times, vec![0.003, 0.03]);
    assert_eq!(p.weights, TdWeights::Area);
    assert_eq!(p.range, TdRange::Percentile(1.0));
    assert_eq!(s.id(), "td/v1/unit/t=0.003,0.03/k=200/b=128/w=area/r=p1");
    assert_eq!(DescriptorSpec::parse(&s.id()).unwrap(), s);
}

#[test]
fn laplacian_part_is_written_only_when_not_cotan() {
    for kind in DescriptorKind::ALL.into_iter().filter(|k| k.is_spectral()) {
        let cotan = DescriptorSpec::default_for(kind).with_laplacian(LaplacianKind::Cotan).unwrap();
        assert!(!cotan.id().contains("L="), "{}", cotan.id());
        let robust = cotan.clone().with_laplacian(LaplacianKind::Robust).unwrap();
        assert_eq!(robust.id(), format!("{}/L=robust", cotan.id()));
        assert_eq!(DescriptorSpec::parse(&robust.id()).unwrap(), robust);
        let explicit = DescriptorSpec::parse(&format!("{}/L=cotan", cotan.id())).unwrap();
        assert_eq!(explicit, cotan);
    }
    for l in [LaplacianKind::Points, LaplacianKind::Auto] {
        let s = DescriptorSpec::default_for(DescriptorKind::Td).with_laplacian(l).unwrap();
        assert_eq!(DescriptorSpec::parse(&s.id()).unwrap(), s);
    }
    let s = DescriptorSpec::parse("shapedna/L=robust").unwrap();
    assert_eq!(s.id(), "shapedna/v1/n=50/b=128/L=robust");
    assert!(DescriptorSpec::default_for(DescriptorKind::D2)
        .with_laplacian(LaplacianKind::Robust)
        .is_err());
}

#[test]
fn bad_ids_are_typed_errors() {
    for bad in [
        "",
        "nope",
        "td/t=-1",
        "td/t=abc",
        "td/k=1",
        "td/b=64",
        "td/v2",
        "td/r=3:1",
        "td/r=q0.5",
        "td/dn=0",
        "td/dn=1",
        "td/dn=0.01:0.1",
        "d2/t=0.1",
        "shapedna/n=0",
        "shapedna/n=129",
        "evd/m=1",
        "td/unknown=1",
        "td/L=igl",
        "d2/L=robust",
        "evd/L=cotan",
    ] {
        assert!(
            matches!(DescriptorSpec::parse(bad), Err(DescriptorError::InvalidSpec(_))),
            "{bad:?} should be rejected"
        );
    }
}
