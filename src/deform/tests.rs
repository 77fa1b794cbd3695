//! Property tests of the deformation maps: zero amounts are the identity bit for bit, backward
//! inverts forward, chains of a map and its inverse are the identity, analytic Jacobians match
//! central differences, lattice Newton inversion reaches its tolerance.

use super::*;
use glam::{DVec3, Vec3};
use proptest::prelude::*;

fn arb_unit() -> impl Strategy<Value = [f32; 3]> {
    prop::array::uniform3(-1.0f32..1.0).prop_filter("non-zero", |a| Vec3::from(*a).length() > 0.2)
}

fn arb_point() -> impl Strategy<Value = [f32; 3]> {
    prop::array::uniform3(-0.5f32..0.5)
}

/// Analytic deformations with moderate amounts (no folds within |p| < 0.9).
fn arb_analytic() -> impl Strategy<Value = Deformation> {
    prop_oneof![
        (prop::array::uniform9(-0.3f32..0.3), arb_point(), arb_point()).prop_map(|(m, t, c)| {
            let mut matrix = [[0.0f32; 3]; 3];
            for r in 0..3 {
                for k in 0..3 {
                    matrix[r][k] = m[3 * r + k] + if r == k { 1.0 } else { 0.0 };
                }
            }
            Deformation::Affine { matrix, translate: t, pivot: Some(c) }
        }),
        (arb_unit(), arb_point(), -200.0f32..200.0).prop_map(|(axis, c, k)| Deformation::Twist { axis, pivot: Some(c), degrees_per_unit: k }),
        (arb_unit(), arb_unit(), arb_point(), -120.0f32..120.0, 0.3f32..1.5)
            .prop_filter("toward not parallel", |(a, d, ..)| Vec3::from(*a).normalize().cross(Vec3::from(*d).normalize()).length() > 0.3)
            .prop_map(|(axis, toward, c, degrees, length)| Deformation::Bend { axis, toward, pivot: Some(c), degrees, length: length.max(degrees.abs().to_radians() * 1.2) }),
        (arb_unit(), arb_point(), -0.5f32..0.5).prop_map(|(axis, c, rate)| Deformation::Taper { axis, pivot: Some(c), rate }),
    ]
}

fn zero_amount(d: &Deformation) -> Deformation {
    match d.clone() {
        Deformation::Affine { pivot, .. } => Deformation::Affine { matrix: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translate: [0.0; 3], pivot },
        Deformation::Twist { axis, pivot, .. } => Deformation::Twist { axis, pivot, degrees_per_unit: 0.0 },
        Deformation::Bend { axis, toward, pivot, length, .. } => Deformation::Bend { axis, toward, pivot, degrees: 0.0, length },
        Deformation::Taper { axis, pivot, .. } => Deformation::Taper { axis, pivot, rate: 0.0 },
        other => other,
    }
}

/// A lattice over `[-0.5, 0.5]^3` with interior points moved by up to `amp`.
fn arb_lattice(amp: f32) -> impl Strategy<Value = Deformation> {
    (2usize..5, 2usize..5, 3usize..6, prop::collection::vec((prop::array::uniform3(0usize..16), prop::array::uniform3(-amp..amp)), 1..6)).prop_map(|(nx, ny, nz, raw)| {
        let points = [nx, ny, nz];
        let mut moves: Vec<ControlMove> = vec![];
        for (at, by) in raw {
            let at = [at[0] % nx, at[1] % ny, at[2] % nz];
            if !moves.iter().any(|m| m.at == at) {
                moves.push(ControlMove { at, by });
            }
        }
        Deformation::Lattice { min: [-0.5; 3], max: [0.5; 3], points, moves }
    })
}

fn no_problems(d: &Deformation) {
    let mut p = vec![];
    d.problems("test", &mut p);
    assert!(p.is_empty(), "{p:?}");
}

/// Distance of `p` from the bend's span ends along its axis (the Jacobian jumps there).
fn near_kink(map: &Map, p: DVec3) -> bool {
    match map {
        Map::Bend(b) => {
            let t = b.a.dot(p - b.c);
            t.abs() < 1e-4 || (t - b.length).abs() < 1e-4
        }
        _ => false,
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn zero_amount_is_the_identity_bit_for_bit(d in arb_analytic(), p in prop::array::uniform3(-10.0f32..10.0)) {
        let z = zero_amount(&d);
        no_problems(&z);
        let m = Map::compile(&z, Vec3::new(0.1, -0.2, 0.3));
        let p = Vec3::from(p).as_dvec3();
        let q = m.forward(p);
        prop_assert_eq!(q.to_array().map(f64::to_bits), p.to_array().map(f64::to_bits), "{} moved {} to {}", z.kind(), p, q);
        prop_assert_eq!(m.forward(p).as_vec3(), p.as_vec3());
    }

    #[test]
    fn lattice_at_rest_is_the_identity(nx in 2usize..8, ny in 2usize..8, nz in 2usize..8, p in prop::array::uniform3(-1.0f32..1.0)) {
        let rest = [vec![], vec![ControlMove { at: [1, 1, 1], by: [0.0; 3] }]];
        for moves in rest {
            let d = Deformation::Lattice { min: [-0.6, -0.5, -0.7], max: [0.5, 0.6, 0.4], points: [nx, ny, nz], moves };
            no_problems(&d);
            let m = Map::compile(&d, Vec3::ZERO);
            let p = Vec3::from(p).as_dvec3();
            prop_assert_eq!(m.forward(p).to_array().map(f64::to_bits), p.to_array().map(f64::to_bits));
            prop_assert_eq!(m.backward(p, &mut Solver::new(1e-9)).unwrap(), Some(p));
            prop_assert_eq!(m.jacobian(p), glam::DMat3::IDENTITY);
        }
    }

    #[test]
    fn backward_inverts_forward(d in arb_analytic(), p in arb_point()) {
        no_problems(&d);
        let m = Map::compile(&d, Vec3::ZERO);
        let p = Vec3::from(p).as_dvec3();
        prop_assume!(m.orientation(p) > 0.05);
        let q = m.forward(p);
        let back = m.backward(q, &mut Solver::new(1e-9)).unwrap().expect("a preimage");
        prop_assert!((back - p).length() < 1e-9, "{}: {} -> {} -> {}", d.kind(), p, q, back);
    }

    #[test]
    fn chain_of_a_map_and_its_inverse_is_the_identity(d in prop_oneof![arb_analytic(), arb_lattice(0.15)], p in arb_point()) {
        no_problems(&d);
        let m = Map::compile(&d, Vec3::ZERO);
        let p = Vec3::from(p).as_dvec3();
        prop_assume!(m.orientation(p) > 0.05);
        let chain = Map::Chain(vec![m.clone(), Map::Inverse(Box::new(m.clone()))]);
        let q = chain.forward(p);
        prop_assert!((q - p).length() < 1e-9, "{}: {} -> {}", d.kind(), p, q);
        let j = chain.jacobian(p);
        prop_assert!((j - glam::DMat3::IDENTITY).abs().to_cols_array().iter().all(|e| *e < 1e-8), "{j}");
    }

    #[test]
    fn spec_chains_of_inverse_pairs_are_the_identity(axis in arb_unit(), c in arb_point(), k in -200.0f32..200.0, s in 0.5f32..2.0, p in arb_point()) {
        let twist = |k: f32| Deformation::Twist { axis, pivot: Some(c), degrees_per_unit: k };
        let stretch = |s: f32| Deformation::Affine { matrix: [[s, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0 / s]], translate: [0.0; 3], pivot: Some(c) };
        let d = Deformation::Chain(vec![twist(k), stretch(s), stretch(1.0 / s), twist(-k)]);
        no_problems(&d);
        let m = Map::compile(&d, Vec3::ZERO);
        let p = Vec3::from(p).as_dvec3();
        prop_assert!((m.forward(p) - p).length() < 1e-6, "{}", m.forward(p));
    }

    #[test]
    fn analytic_jacobians_match_central_differences(d in prop_oneof![arb_analytic(), arb_lattice(0.2)], p in arb_point()) {
        let m = Map::compile(&d, Vec3::ZERO);
        let p = Vec3::from(p).as_dvec3();
        prop_assume!(!near_kink(&m, p));
        let h = 1e-6;
        let j = m.jacobian(p);
        for k in 0..3 {
            let e = DVec3::AXES[k] * h;
            let fd = (m.forward(p + e) - m.forward(p - e)) / (2.0 * h);
            let col = j.col(k);
            prop_assert!((fd - col).length() < 1e-6 * (1.0 + col.length()), "{} column {k}: analytic {col} vs fd {fd} at {p}", d.kind());
        }
        if let Map::Taper(t) = &m {
            let s = t.scale_at(p);
            prop_assert!((j.determinant() - s * s).abs() < 1e-9);
        }
        if let Map::Bend(b) = &m {
            prop_assert!((j.determinant() - b.det(p)).abs() < 1e-9);
        }
    }

    #[test]
    fn lattice_newton_reaches_its_tolerance(d in arb_lattice(0.12), p in prop::array::uniform3(-0.49f32..0.49)) {
        no_problems(&d);
        let m = Map::compile(&d, Vec3::ZERO);
        let p = Vec3::from(p).as_dvec3();
        prop_assume!(m.orientation(p) > 0.1);
        let q = m.forward(p);
        let tol = 1e-3 / 128.0;
        let mut solver = Solver::new(tol);
        match m.backward(q, &mut solver) {
            Ok(Some(back)) => {
                // the preimage maps onto q (if p was in a fold-free neighbourhood it is p itself)
                prop_assert!((m.forward(back) - q).length() < tol, "{} -> {} -> {}", p, q, back);
            }
            other => prop_assert!(false, "{:?} for {} -> {}", other, p, q),
        }
    }
}

#[test]
fn bend_of_a_unit_span_by_90_degrees_lands_on_the_quarter_circle() {
    // axis z, towards x, pivot 0, 90 degrees over length pi/2: radius 1, centre (1, 0, 0)
    let d = Deformation::Bend { axis: [0.0, 0.0, 1.0], toward: [1.0, 0.0, 0.0], pivot: Some([0.0; 3]), degrees: 90.0, length: std::f32::consts::FRAC_PI_2 };
    let m = Map::compile(&d, Vec3::ZERO);
    let end = m.forward(DVec3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2 as f32 as f64));
    assert!((end - DVec3::new(1.0, 0.0, 1.0)).length() < 1e-6, "{end}");
    // past the span: along the end tangent (+x)
    let after = m.forward(DVec3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2 as f32 as f64 + 0.5));
    assert!((after - DVec3::new(1.5, 0.0, 1.0)).length() < 1e-6, "{after}");
    // before the span: untouched; det J = 1 - u / R in the span
    assert_eq!(m.forward(DVec3::new(0.3, 0.2, -0.1)), DVec3::new(0.3, 0.2, -0.1));
    assert!((m.orientation(DVec3::new(0.25, 0.0, 0.5)) - 0.75).abs() < 1e-6);
}

#[test]
fn twist_turns_by_degrees_per_unit_along_the_axis() {
    let d = Deformation::Twist { axis: [0.0, 0.0, 2.0], pivot: None, degrees_per_unit: 90.0 };
    let m = Map::compile(&d, Vec3::ZERO);
    let q = m.forward(DVec3::new(1.0, 0.0, 1.0));
    assert!((q - DVec3::new(0.0, 1.0, 1.0)).length() < 1e-12, "{q}");
}

#[test]
fn problems_name_the_field() {
    let bad = Deformation::Chain(vec![
        Deformation::Bend { axis: [0.0, 0.0, 1.0], toward: [0.0, 0.0, 3.0], pivot: None, degrees: 200.0, length: 0.0 },
        Deformation::Lattice { min: [0.0; 3], max: [1.0; 3], points: [2, 2, 1], moves: vec![] },
        Deformation::Lattice { min: [0.0; 3], max: [1.0; 3], points: [2, 2, 2], moves: vec![ControlMove { at: [2, 0, 0], by: [0.1; 3] }] },
        Deformation::Affine { matrix: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]], translate: [0.0; 3], pivot: None },
    ]);
    let mut p = vec![];
    bad.problems("operations[0] (Deform).deformation", &mut p);
    assert_eq!(p.len(), 6, "{p:#?}");
    assert!(p[0].starts_with("operations[0] (Deform).deformation (Chain)[0] (Bend): toward"), "{}", p[0]);
    assert!(p.iter().any(|s| s.contains("points [2, 2, 1]")));
    assert!(p.iter().any(|s| s.contains("(Lattice).moves[0]: control point [2, 0, 0] outside")));
    assert!(p.iter().any(|s| s.contains("singular")));
}

#[test]
fn jacobian_sampling_finds_the_fold_of_a_bend_past_its_centre() {
    // radius of curvature L / theta = 0.2 / (pi / 2) = 0.127: a region reaching u = 0.2 folds
    let d = Deformation::Bend { axis: [0.0, 0.0, 1.0], toward: [1.0, 0.0, 0.0], pivot: Some([0.0; 3]), degrees: 90.0, length: 0.2 };
    let m = Map::compile(&d, Vec3::ZERO);
    let b = crate::dataset::Aabb::new(Vec3::new(-0.2, -0.1, -0.1), Vec3::new(0.2, 0.1, 0.3));
    let s = sample_jacobian(&m, b, 0.01, &|_| true).unwrap();
    let msg = jacobian_problem(&s).expect("folds");
    assert!(msg.contains("folds") && s.worst.x > 0.127, "{msg}");
    let small = crate::dataset::Aabb::new(Vec3::new(-0.05, -0.1, -0.1), Vec3::new(0.05, 0.1, 0.3));
    let s = sample_jacobian(&m, small, 0.01, &|_| true).unwrap();
    assert!(jacobian_problem(&s).is_none(), "{s:?}");
    assert!((s.min_det - (1.0 - 0.05 / 0.2 * std::f64::consts::FRAC_PI_2)).abs() < 1e-6, "{}", s.min_det);
}
