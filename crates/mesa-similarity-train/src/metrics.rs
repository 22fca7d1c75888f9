//! Ranking metrics: ROC-AUC, Spearman correlation, pairwise ranking accuracy.

/// ROC-AUC of `scores` for binary `labels` (Mann–Whitney U with average ranks for ties).
/// `None` when one class is absent.
pub fn roc_auc(scores: &[f32], labels: &[bool]) -> Option<f64> {
    assert_eq!(scores.len(), labels.len(), "roc_auc: length mismatch");
    let n_pos = labels.iter().filter(|&&l| l).count();
    let n_neg = labels.len() - n_pos;
    if n_pos == 0 || n_neg == 0 {
        return None;
    }
    let ranks = average_ranks(scores);
    let sum_pos: f64 = ranks
        .iter()
        .zip(labels)
        .filter(|(_, &l)| l)
        .map(|(r, _)| *r)
        .sum();
    let u = sum_pos - (n_pos as f64) * (n_pos as f64 + 1.0) / 2.0;
    Some(u / (n_pos as f64 * n_neg as f64))
}

/// 1-based ranks, ties sharing their average rank. NaN sorts lowest.
pub fn average_ranks(values: &[f32]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    let key = |i: usize| {
        if values[i].is_nan() {
            f32::NEG_INFINITY
        } else {
            values[i]
        }
    };
    order.sort_by(|&a, &b| key(a).total_cmp(&key(b)));
    let mut ranks = vec![0.0; values.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && key(order[j + 1]) == key(order[i]) {
            j += 1;
        }
        let avg = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            ranks[k] = avg;
        }
        i = j + 1;
    }
    ranks
}

/// Spearman rank correlation of `a` and `b`; `None` if either is constant or fewer than 2 values.
pub fn spearman(a: &[f32], b: &[f32]) -> Option<f64> {
    assert_eq!(a.len(), b.len(), "spearman: length mismatch");
    if a.len() < 2 {
        return None;
    }
    let ra = average_ranks(a);
    let rb = average_ranks(b);
    pearson(&ra, &rb)
}

fn pearson(a: &[f64], b: &[f64]) -> Option<f64> {
    let n = a.len() as f64;
    let ma = a.iter().sum::<f64>() / n;
    let mb = b.iter().sum::<f64>() / n;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    if saa <= 0.0 || sbb <= 0.0 {
        return None;
    }
    Some(sab / (saa * sbb).sqrt())
}

/// Fraction of `(positive, negative)` score pairs ranked correctly (ties count one half).
pub fn ranking_accuracy(pairs: &[(f32, f32)]) -> Option<f64> {
    if pairs.is_empty() {
        return None;
    }
    let good: f64 = pairs
        .iter()
        .map(|(p, n)| {
            if p > n {
                1.0
            } else if p == n {
                0.5
            } else {
                0.0
            }
        })
        .sum();
    Some(good / pairs.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute-force AUC: fraction of (pos, neg) pairs ordered correctly, ties one half.
    fn auc_brute(s: &[f32], l: &[bool]) -> f64 {
        let mut good = 0.0;
        let mut n = 0.0;
        for (i, &li) in l.iter().enumerate() {
            for (j, &lj) in l.iter().enumerate() {
                if li && !lj {
                    n += 1.0;
                    good += if s[i] > s[j] {
                        1.0
                    } else if s[i] == s[j] {
                        0.5
                    } else {
                        0.0
                    };
                }
            }
        }
        good / n
    }

    #[test]
    fn auc_matches_brute_force_with_ties() {
        let s = [0.1, 0.4, 0.4, 0.35, 0.8, 0.1, 0.9, 0.4];
        let l = [false, true, false, true, true, false, true, false];
        let a = roc_auc(&s, &l).unwrap();
        assert!((a - auc_brute(&s, &l)).abs() < 1e-12, "{a}");
        assert!(roc_auc(&s, &[true; 8]).is_none());
    }

    #[test]
    fn spearman_of_monotone_is_one() {
        let a = [1.0, 2.0, 3.0, 10.0];
        let b = [0.1, 0.5, 0.6, 0.61];
        assert!((spearman(&a, &b).unwrap() - 1.0).abs() < 1e-12);
        let c = [0.61, 0.6, 0.5, 0.1];
        assert!((spearman(&a, &c).unwrap() + 1.0).abs() < 1e-12);
        assert!(spearman(&a, &[1.0; 4]).is_none());
    }

    #[test]
    fn ranking_accuracy_counts() {
        let r = ranking_accuracy(&[(1.0, 0.0), (0.0, 1.0), (0.5, 0.5), (0.9, 0.1)]).unwrap();
        assert!((r - 0.625).abs() < 1e-12);
    }
}
