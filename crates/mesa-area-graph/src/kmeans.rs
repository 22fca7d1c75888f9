//! Deterministic k-means (farthest-point initialisation + Lloyd) and the elbow criterion used
//! by graph completion (supp. Alg. 1).

/// A 2-D point (an area centre, graph frame).
pub type Point = [f64; 2];

fn dist2(a: &Point, b: &Point) -> f64 {
    let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
    dx * dx + dy * dy
}

/// The result of one k-means run.
#[derive(Debug, Clone, PartialEq)]
pub struct KMeans {
    /// Cluster index of every point.
    pub labels: Vec<usize>,
    /// Cluster centres.
    pub centres: Vec<Point>,
    /// Sum of squared distances of the points to their centres.
    pub inertia: f64,
}

/// k-means with a deterministic farthest-point initialisation: the first centre is the point
/// nearest the mean (ties: lowest index), each next one the point farthest from its nearest
/// chosen centre (ties: lowest index); then Lloyd iterations until the labels stop changing or
/// `max_iterations`. `k` is clamped to `1..=points.len()`. Deterministic for a given point order.
pub fn kmeans(points: &[Point], k: usize, max_iterations: usize) -> KMeans {
    let n = points.len();
    if n == 0 {
        return KMeans {
            labels: Vec::new(),
            centres: Vec::new(),
            inertia: 0.0,
        };
    }
    let k = k.clamp(1, n);
    let mean = mean_of(points.iter());
    let first = argmin(points.iter().map(|p| dist2(p, &mean)));
    let mut centres = vec![points[first]];
    let mut nearest: Vec<f64> = points.iter().map(|p| dist2(p, &points[first])).collect();
    while centres.len() < k {
        let far = argmax(nearest.iter().copied());
        let c = points[far];
        centres.push(c);
        for (d, p) in nearest.iter_mut().zip(points) {
            *d = d.min(dist2(p, &c));
        }
    }
    let mut labels = vec![usize::MAX; n];
    for _ in 0..max_iterations.max(1) {
        let mut changed = false;
        for (l, p) in labels.iter_mut().zip(points) {
            let best = argmin(centres.iter().map(|c| dist2(p, c)));
            if *l != best {
                *l = best;
                changed = true;
            }
        }
        if !changed {
            break;
        }
        for (ci, c) in centres.iter_mut().enumerate() {
            let members = points
                .iter()
                .zip(&labels)
                .filter(|(_, &l)| l == ci)
                .map(|(p, _)| p);
            // An empty cluster keeps its centre.
            if let Some(m) = mean_of_nonempty(members) {
                *c = m;
            }
        }
    }
    let inertia = points
        .iter()
        .zip(&labels)
        .map(|(p, &l)| dist2(p, &centres[l]))
        .sum();
    KMeans {
        labels,
        centres,
        inertia,
    }
}

fn mean_of<'a>(it: impl Iterator<Item = &'a Point>) -> Point {
    mean_of_nonempty(it).unwrap_or([0.0, 0.0])
}

fn mean_of_nonempty<'a>(it: impl Iterator<Item = &'a Point>) -> Option<Point> {
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
    for p in it {
        sx += p[0];
        sy += p[1];
        n += 1;
    }
    (n > 0).then(|| [sx / n as f64, sy / n as f64])
}

fn argmin(it: impl Iterator<Item = f64>) -> usize {
    let mut best = (0usize, f64::INFINITY);
    for (i, v) in it.enumerate() {
        if v < best.1 {
            best = (i, v);
        }
    }
    best.0
}

fn argmax(it: impl Iterator<Item = f64>) -> usize {
    let mut best = (0usize, f64::NEG_INFINITY);
    for (i, v) in it.enumerate() {
        if v > best.1 {
            best = (i, v);
        }
    }
    best.0
}

/// Parameters of [`choose_k`].
#[derive(Debug, Clone, Copy)]
pub struct ElbowRule {
    /// RMS distance of the points to their mean below which they are one cluster (px).
    pub min_spread: f64,
    /// The knee k is accepted only when inertia(k) ≤ this · inertia(k−1).
    pub max_drop_ratio: f64,
}

/// Picks k from the inertia curve `inertia[k-1] = I(k)`, k = 1..=K, of `n_points` points.
///
/// * One cluster when there are < 2 points, when I(1) is 0, or when the RMS spread
///   sqrt(I(1)/n) is below [`ElbowRule::min_spread`].
/// * K = 2 (no interior point): 2 when I(2) ≤ ratio·I(1), else 1.
/// * Otherwise the elbow: on the normalised curve (x = (k−1)/(K−1), y = I(k)/I(1)) the interior
///   point farthest below the chord from k = 1 to k = K. It is accepted only when the drop into
///   it is sharp, I(k) ≤ ratio·I(k−1); a smooth curve (one blob) has no knee and gives 1.
pub fn choose_k(inertia: &[f64], n_points: usize, rule: ElbowRule) -> usize {
    let kk = inertia.len();
    if n_points < 2 || kk < 2 {
        return 1;
    }
    let i1 = inertia[0];
    if i1 <= 0.0 || (i1 / n_points as f64).sqrt() < rule.min_spread {
        return 1;
    }
    let sharp = |k: usize| inertia[k - 1] <= rule.max_drop_ratio * inertia[k - 2];
    if kk == 2 {
        return if sharp(2) { 2 } else { 1 };
    }
    let yk = inertia[kk - 1] / i1;
    // Chord from (0, 1) to (1, yk): y = 1 + (yk − 1)·x. Vertical gap is proportional to the
    // perpendicular distance (same chord for all points).
    let mut best: Option<(usize, f64)> = None;
    for k in 2..kk {
        let x = (k - 1) as f64 / (kk - 1) as f64;
        let y = inertia[k - 1] / i1;
        let gap = 1.0 + (yk - 1.0) * x - y;
        if gap > 0.0 && best.is_none_or(|(_, g)| gap > g) {
            best = Some((k, gap));
        }
    }
    match best {
        Some((k, _)) if sharp(k) => k,
        _ => 1,
    }
}

/// Clusters `points` with k from the elbow over k = 1..=min(n, max_k) (stopping once the
/// inertia reaches 0). Returns the chosen k-means run.
pub fn cluster(points: &[Point], max_k: usize, max_iterations: usize, rule: ElbowRule) -> KMeans {
    let n = points.len();
    let kmax = max_k.clamp(1, n.max(1));
    let mut runs: Vec<KMeans> = Vec::with_capacity(kmax);
    for k in 1..=kmax {
        let r = kmeans(points, k, max_iterations);
        let zero = r.inertia <= 1e-9;
        runs.push(r);
        if zero {
            break;
        }
    }
    // Past the number of distinct points the inertia stays 0: extend the curve by one such
    // point so that a knee at the last computed k is an interior point.
    let mut curve: Vec<f64> = runs.iter().map(|r| r.inertia).collect();
    if curve.len() < kmax && curve.last().is_some_and(|&v| v <= 1e-9) {
        curve.push(0.0);
    }
    let k = choose_k(&curve, n, rule).min(runs.len());
    runs.swap_remove(k - 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    const RULE: ElbowRule = ElbowRule {
        min_spread: 50.0,
        max_drop_ratio: 0.5,
    };

    /// A small deterministic generator (xorshift64*), uniform in [0, 1).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
        }
        /// Approximately normal (sum of 4 uniforms, unit variance).
        fn normal(&mut self) -> f64 {
            let s: f64 = (0..4).map(|_| self.next()).sum();
            (s - 2.0) * 3f64.sqrt()
        }
    }

    fn blobs(centres: &[Point], per: usize, sigma: f64, seed: u64) -> Vec<Point> {
        let mut rng = Rng(seed);
        let mut pts = Vec::new();
        for _ in 0..per {
            for c in centres {
                pts.push([c[0] + sigma * rng.normal(), c[1] + sigma * rng.normal()]);
            }
        }
        pts
    }

    fn k_of(points: &[Point]) -> usize {
        let r = cluster(points, 16, 100, RULE);
        r.centres.len()
    }

    #[test]
    fn kmeans_separates_two_groups_exactly() {
        let pts = vec![[0.0, 0.0], [1.0, 0.0], [100.0, 0.0], [101.0, 0.0]];
        let r = kmeans(&pts, 2, 100);
        assert_eq!(r.labels[0], r.labels[1]);
        assert_eq!(r.labels[2], r.labels[3]);
        assert_ne!(r.labels[0], r.labels[2]);
        assert!((r.inertia - 1.0).abs() < 1e-9);
    }

    #[test]
    fn inertia_matches_brute_force_for_k1() {
        let pts = blobs(&[[10.0, 20.0]], 30, 7.0, 3);
        let r = kmeans(&pts, 1, 100);
        let m = mean_of(pts.iter());
        let brute: f64 = pts.iter().map(|p| dist2(p, &m)).sum();
        assert!((r.inertia - brute).abs() < 1e-6 * brute);
    }

    #[test]
    fn elbow_one_cluster() {
        // A tight blob (spread rule) and a wide one (no knee).
        assert_eq!(k_of(&blobs(&[[300.0, 200.0]], 40, 10.0, 1)), 1);
        assert_eq!(k_of(&blobs(&[[300.0, 200.0]], 60, 120.0, 2)), 1);
        // Uniform over the frame: no structure either.
        let mut rng = Rng(9);
        let uni: Vec<Point> = (0..60)
            .map(|_| [640.0 * rng.next(), 480.0 * rng.next()])
            .collect();
        assert_eq!(k_of(&uni), 1);
    }

    #[test]
    fn elbow_two_three_five_clusters() {
        let two = blobs(&[[100.0, 100.0], [500.0, 380.0]], 15, 12.0, 5);
        assert_eq!(k_of(&two), 2);
        let three = blobs(
            &[[100.0, 100.0], [520.0, 120.0], [300.0, 400.0]],
            12,
            12.0,
            6,
        );
        assert_eq!(k_of(&three), 3);
        let five = blobs(
            &[
                [80.0, 80.0],
                [560.0, 80.0],
                [320.0, 240.0],
                [80.0, 400.0],
                [560.0, 400.0],
            ],
            10,
            10.0,
            7,
        );
        let r = cluster(&five, 16, 100, RULE);
        assert_eq!(r.centres.len(), 5);
        // Each true cluster maps to one label.
        for c in 0..5 {
            let l = r.labels[c];
            assert!((0..10).all(|i| r.labels[i * 5 + c] == l));
        }
    }

    #[test]
    fn elbow_small_sets() {
        assert_eq!(k_of(&[[5.0, 5.0]]), 1);
        assert_eq!(k_of(&[[5.0, 5.0], [40.0, 5.0]]), 1); // within the spread
        assert_eq!(k_of(&[[5.0, 5.0], [600.0, 400.0]]), 2);
        // Repeated identical points: 2 distinct locations.
        let pts = vec![
            [0.0, 0.0],
            [0.0, 0.0],
            [400.0, 0.0],
            [400.0, 0.0],
            [400.0, 0.0],
        ];
        assert_eq!(k_of(&pts), 2);
    }
}
