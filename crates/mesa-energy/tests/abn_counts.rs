//! ABN on larger synthetic hierarchies: the invariants that hold on them, and the counts
//! (printed with `--nocapture`).

use mesa_core::Affine2;
use mesa_energy::fixtures::{graph, hierarchy, second_view};
use mesa_energy::{BoxOverlapSimilarity, GraphMatcher, MatcherConfig, SimilarityFill};

#[test]
fn abn_counts_on_hierarchies() {
    let warp = Affine2::new(0.97, 0.97, 12.0, 8.0);
    for seed in 0..4u64 {
        let b0 = hierarchy(seed, 3, 16);
        let b1 = second_view(&b0, warp, 4.0, seed + 100);
        let (g0, g1) = (graph(&b0), graph(&b1));
        let mut row = Vec::new();
        let mut results = Vec::new();
        for (name, fill, no_abn) in [
            ("lazy+abn", SimilarityFill::Lazy, false),
            ("lazy", SimilarityFill::Lazy, true),
            ("full+abn", SimilarityFill::Full, false),
            ("full", SimilarityFill::Full, true),
        ] {
            let cfg = MatcherConfig {
                fill,
                no_abn,
                ..MatcherConfig::indoor()
            };
            let out = GraphMatcher::new(cfg)
                .unwrap()
                .match_graphs(&g0, &g1, &mut BoxOverlapSimilarity::from_affine(warp))
                .unwrap();
            if fill == SimilarityFill::Full {
                assert_eq!(out.stats.computed + out.stats.pruned, out.stats.matrix_size);
            }
            if no_abn {
                assert_eq!(out.stats.pruned, 0);
            }
            results.push(out.clone());
            row.push(format!(
                "{name}: computed {} pruned {} matches {}",
                out.stats.computed,
                out.stats.pruned,
                out.matches.len()
            ));
        }
        // The fill changes what is scored, never the result.
        assert_eq!(results[0].matches, results[2].matches);
        assert_eq!(results[1].matches, results[3].matches);
        assert!(results[0].stats.computed <= results[2].stats.computed);
        eprintln!("seed {seed} nodes {}: {}", b0.len() + 1, row.join(" | "));
    }
}
