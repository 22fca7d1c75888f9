//! The printed area table of `cargo xtask eval` and its `summary.json` / `pairs.csv` forms.

use std::fmt::Write as _;

use mesa_eval::area::{summarise_areas, AreaPairMetrics, AMP_THRESHOLDS};
use serde_json::{json, Value};

use super::batch::Run;
use crate::stats::median;

/// The area table of `runs` on `set` (one row per similarity backend: pairs, matches per pair,
/// AOR per match and per pair, AMP@0.6/0.7/0.8 per match, AreaNum, median similarity calls,
/// pruning share and stage times) and its JSON.
pub(super) fn table(set: &str, runs: &[Run]) -> (String, Value) {
    let mut s = String::new();
    let _ = writeln!(s, "\n{set}");
    let _ = writeln!(
        s,
        "  {:<11} {:>5} {:>7} {:>8} {:>8} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>8} {:>8} {:>8}",
        "similarity",
        "pairs",
        "matches",
        "AOR/m",
        "AOR/pair",
        "AMP.6",
        "AMP.7",
        "AMP.8",
        "AreaNum",
        "calls",
        "pruned",
        "sim ms",
        "graph ms",
        "total ms"
    );
    let mut out = serde_json::Map::new();
    for r in runs {
        let m: Vec<AreaPairMetrics> = r.metrics.iter().map(|(_, m)| m.clone()).collect();
        let sum = summarise_areas(&m, &AMP_THRESHOLDS);
        let t = |k: &str| median(r.timings.get(k).cloned().unwrap_or_default());
        let graph_ms = t("graphs") + t("cuts") + t("refinement");
        let _ = writeln!(
            s,
            "  {:<11} {:>5} {:>7.1} {:>8.3} {:>8.3} {:>7.3} {:>7.3} {:>7.3} {:>7.1} {:>7.0} {:>6.1}% {:>8.1} {:>8.1} {:>8.1}",
            r.similarity,
            sum.pairs,
            sum.matches_per_pair,
            sum.mean_aor_per_match,
            sum.mean_aor_per_pair,
            sum.amp_per_match.first().copied().unwrap_or(f64::NAN),
            sum.amp_per_match.get(1).copied().unwrap_or(f64::NAN),
            sum.amp_per_match.get(2).copied().unwrap_or(f64::NAN),
            sum.area_num,
            median(r.calls.clone()),
            100.0 * median(r.pruned_share.clone()),
            t("similarity") + t("similarity_prepare"),
            graph_ms,
            t("total"),
        );
        if r.failed > 0 {
            let _ = writeln!(s, "    ({} pairs failed or unfinished)", r.failed);
        }
        if r.metrics.len() < r.match_counts.len() {
            let n = r.match_counts.len();
            let mean = r.match_counts.iter().sum::<usize>() as f64 / n.max(1) as f64;
            let _ = writeln!(
                s,
                "    ({} of {n} pairs have no dense GT, so no area metrics; {mean:.1} area matches per pair over all {n})",
                n - r.metrics.len()
            );
        }
        let timings: serde_json::Map<String, Value> = r
            .timings
            .iter()
            .map(|(k, v)| (k.clone(), json!(median(v.clone()))))
            .collect();
        out.insert(
            r.similarity.clone(),
            json!({
                "summary": sum,
                "failed_pairs": r.failed,
                "median_similarity_calls": median(r.calls.clone()),
                "median_pruned_share": median(r.pruned_share.clone()),
                "median_timings_ms": timings,
                "pairs": r.metrics.iter().map(|(n, m)| json!({"name": n, "matches": m.num_matches, "mean_aor": m.mean_aor, "mean_aor_ref": m.mean_aor_ref, "acr": m.acr})).collect::<Vec<_>>(),
            }),
        );
    }
    (s, Value::Object(out))
}

/// `pairs.csv`: the area metrics of every pair with dense GT, per backend.
pub(super) fn csv(runs: &[Run]) -> String {
    let mut s = String::from("similarity,pair,matches,mean_aor,mean_aor_ref,acr\n");
    for r in runs {
        for (n, m) in &r.metrics {
            let _ = writeln!(
                s,
                "{},{},{},{:.4},{:.4},{:.4}",
                r.similarity, n, m.num_matches, m.mean_aor, m.mean_aor_ref, m.acr
            );
        }
    }
    s
}
