//! `BinaryMrf` against exhaustive minimisation (n ≤ 14), including the tie rule.

use mesa_graphcut::{BinaryMrf, MrfError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

struct Terms {
    unary: Vec<(f64, f64)>,
    pairs: Vec<(usize, usize, f64)>,
}

fn energy(t: &Terms, x: &[bool]) -> f64 {
    let mut e = 0.0;
    for (u, &xi) in t.unary.iter().zip(x) {
        e += if xi { u.1 } else { u.0 };
    }
    for &(i, j, w) in &t.pairs {
        if x[i] != x[j] {
            e += w;
        }
    }
    e
}

/// Minimum energy and the union of the label-1 sets of all minimisers.
fn exhaustive(t: &Terms) -> (f64, Vec<bool>) {
    let n = t.unary.len();
    let mut best = f64::INFINITY;
    let mut ones_union = vec![false; n];
    for mask in 0u32..(1 << n) {
        let x: Vec<bool> = (0..n).map(|i| mask >> i & 1 == 1).collect();
        let e = energy(t, &x);
        if e < best {
            best = e;
            ones_union = x;
        } else if e == best {
            ones_union.iter_mut().zip(&x).for_each(|(a, &b)| *a |= b);
        }
    }
    (best, ones_union)
}

fn random_terms(rng: &mut ChaCha8Rng, n: usize, integer: bool) -> Terms {
    let mut value = |lo: f64, hi: f64| {
        if integer {
            rng.random_range(lo as i64..hi as i64) as f64
        } else {
            rng.random_range(lo..hi)
        }
    };
    let unary = (0..n)
        .map(|_| (value(-10.0, 10.0), value(-10.0, 10.0)))
        .collect();
    let mut pairs = Vec::new();
    for i in 0..n {
        for j in 0..n {
            let p: f64 = rng.random();
            if i != j && p < 0.3 {
                let w = if integer {
                    rng.random_range(0..6) as f64
                } else {
                    rng.random_range(0.0..6.0)
                };
                pairs.push((i, j, w));
            }
        }
    }
    Terms { unary, pairs }
}

fn solve(t: &Terms, mrf: &mut BinaryMrf<f64>) -> (Vec<bool>, f64) {
    mrf.reset(t.unary.len());
    for (i, &(a, b)) in t.unary.iter().enumerate() {
        mrf.set_unary(i, a, b).unwrap();
    }
    for &(i, j, w) in &t.pairs {
        mrf.add_potts(i, j, w).unwrap();
    }
    let sol = mrf.solve();
    (sol.labels, sol.energy)
}

#[test]
fn integer_energies_exact_labelling_with_tie_rule() {
    // Integer-valued terms make ties frequent and exact: the returned labelling must be the
    // minimiser with the largest label-1 set.
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let mut mrf = BinaryMrf::<f64>::new(0);
    for round in 0..300 {
        let n = 1 + round % 14;
        let t = random_terms(&mut rng, n, true);
        let (best, ones_union) = exhaustive(&t);
        let (labels, e) = solve(&t, &mut mrf);
        assert_eq!(e, best, "round {round}");
        assert_eq!(energy(&t, &labels), best, "round {round}");
        assert_eq!(labels, ones_union, "round {round}: tie rule");
        assert_eq!(mrf.last_flow(), best, "round {round}: flow = min energy");
    }
}

#[test]
fn real_energies_minimal() {
    let mut rng = ChaCha8Rng::seed_from_u64(32);
    let mut mrf = BinaryMrf::<f64>::new(0);
    for round in 0..200 {
        let n = 1 + round % 14;
        let t = random_terms(&mut rng, n, false);
        let (best, _) = exhaustive(&t);
        let (labels, e) = solve(&t, &mut mrf);
        assert!(
            (e - best).abs() <= 1e-9 * (1.0 + best.abs()),
            "round {round}: {e} vs {best}"
        );
        assert!((mrf.last_flow() - best).abs() <= 1e-9 * (1.0 + best.abs()));
        assert_eq!(energy(&t, &labels), e);
    }
}

#[test]
fn mesa_style_dense_mrf() {
    // The MESA Area MRF: unary (S, 1 - S), tiny Potts weights on all pairs, many zero.
    let mut rng = ChaCha8Rng::seed_from_u64(33);
    let mut mrf = BinaryMrf::<f64>::new(0);
    for round in 0..40 {
        let n = 2 + round % 13;
        let s: Vec<f64> = (0..n).map(|_| rng.random()).collect();
        let mut t = Terms {
            unary: s.iter().map(|&s| (s, 1.0 - s)).collect(),
            pairs: Vec::new(),
        };
        for i in 0..n {
            for j in i + 1..n {
                let w = if rng.random_bool(0.3) {
                    0.02 * rng.random::<f64>()
                } else {
                    0.0
                };
                t.pairs.push((i, j, w));
            }
        }
        let (best, _) = exhaustive(&t);
        let (labels, e) = solve(&t, &mut mrf);
        assert!((e - best).abs() <= 1e-12, "round {round}");
        assert_eq!(energy(&t, &labels), e);
    }
}

#[test]
fn tie_goes_to_label_one() {
    let mut mrf = BinaryMrf::<f64>::new(3);
    mrf.set_unary(0, 0.5, 0.5).unwrap();
    mrf.set_unary(1, 0.0, 0.0).unwrap();
    mrf.set_unary(2, 2.0, 2.0).unwrap();
    let sol = mrf.solve();
    assert_eq!(sol.labels, vec![true, true, true]);
    assert_eq!(sol.energy, 2.5);
    // A tied pair held together by a Potts term still goes to 1 together.
    let mut mrf = BinaryMrf::<i64>::new(2);
    mrf.set_unary(0, 0, 1).unwrap();
    mrf.set_unary(1, 1, 0).unwrap();
    mrf.add_potts(0, 1, 1).unwrap();
    // Energies: 00 -> 1, 11 -> 1, 01 -> 1, 10 -> 3; the minimisers' label-1 sets {}, {1},
    // {0,1} are nested and the largest, {0,1}, is returned.
    let sol = mrf.solve();
    assert_eq!(sol.labels, vec![true, true]);
    assert_eq!(sol.energy, 1);
}

#[test]
fn invalid_terms_are_typed_errors() {
    let mut mrf = BinaryMrf::<f64>::new(2);
    assert!(matches!(
        mrf.set_unary(0, f64::NAN, 0.0),
        Err(MrfError::InvalidUnary {
            node: 0,
            label: 0,
            ..
        })
    ));
    assert!(matches!(
        mrf.set_unary(1, 0.0, f64::INFINITY),
        Err(MrfError::InvalidUnary {
            node: 1,
            label: 1,
            ..
        })
    ));
    assert!(matches!(
        mrf.add_potts(0, 1, -0.1),
        Err(MrfError::InvalidWeight { i: 0, j: 1, .. })
    ));
    assert!(matches!(
        mrf.add_potts(0, 1, f64::NAN),
        Err(MrfError::InvalidWeight { .. })
    ));
    assert_eq!(
        mrf.add_potts(0, 5, 1.0),
        Err(MrfError::NodeOutOfRange {
            node: 5,
            num_nodes: 2
        })
    );
    assert!(mrf.set_unary(2, 0.0, 0.0).is_err());
    // Self pairs are dropped; negative unaries are fine.
    mrf.add_potts(1, 1, 3.0).unwrap();
    assert_eq!(mrf.num_pairs(), 0);
    mrf.set_unary(0, -3.0, -1.0).unwrap();
    let sol = mrf.solve();
    assert_eq!(sol.labels, vec![false, true]);
    assert_eq!(sol.energy, -3.0);
}
