//! Merging matches of overlapping crops.

use std::collections::HashMap;

use mesa_core::Correspondence;

/// Grid non-maximum suppression: of all correspondences whose image-0 point falls into the same
/// `cell_px`-sized cell and whose image-1 point falls into the same cell, keeps the one with the
/// highest score (ties: the first given). Output order follows the first occurrence of each cell
/// pair. Non-finite correspondences are dropped.
pub fn grid_nms(correspondences: &[Correspondence], cell_px: f32) -> Vec<Correspondence> {
    let cell = if cell_px > 0.0 { cell_px } else { 1.0 };
    let key = |c: &Correspondence| {
        (
            (c.x0 / cell).floor() as i64,
            (c.y0 / cell).floor() as i64,
            (c.x1 / cell).floor() as i64,
            (c.y1 / cell).floor() as i64,
        )
    };
    // Best index per cell pair, and the cell pairs in order of first occurrence.
    let mut best: HashMap<(i64, i64, i64, i64), usize> = HashMap::new();
    let mut keys_in_order = Vec::new();
    for (i, c) in correspondences.iter().enumerate() {
        if ![c.x0, c.y0, c.x1, c.y1, c.score]
            .iter()
            .all(|v| v.is_finite())
        {
            continue;
        }
        let k = key(c);
        match best.get_mut(&k) {
            Some(j) if c.score > correspondences[*j].score => *j = i,
            Some(_) => {}
            None => {
                best.insert(k, i);
                keys_in_order.push(k);
            }
        }
    }
    keys_in_order
        .iter()
        .filter_map(|k| best.get(k).map(|&i| correspondences[i]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(x0: f32, y0: f32, x1: f32, y1: f32, score: f32) -> Correspondence {
        Correspondence {
            x0,
            y0,
            x1,
            y1,
            score,
        }
    }

    #[test]
    fn duplicates_collapse_to_best() {
        let input = [
            c(10.2, 10.1, 50.0, 50.0, 0.5),
            c(10.9, 10.6, 50.4, 50.9, 0.9),
            c(30.0, 30.0, 70.0, 70.0, 0.1),
        ];
        let out = grid_nms(&input, 2.0);
        assert_eq!(out, vec![input[1], input[2]]);
    }

    #[test]
    fn same_source_different_target_both_kept() {
        let input = [
            c(10.0, 10.0, 50.0, 50.0, 0.5),
            c(10.0, 10.0, 90.0, 90.0, 0.9),
        ];
        assert_eq!(grid_nms(&input, 2.0).len(), 2);
    }

    #[test]
    fn nan_is_dropped() {
        let input = [c(f32::NAN, 1.0, 1.0, 1.0, 1.0), c(1.0, 1.0, 1.0, 1.0, 1.0)];
        assert_eq!(grid_nms(&input, 2.0).len(), 1);
    }

    #[test]
    fn brute_force_agrees() {
        // Every pair of outputs must be in different cells, and every input's cell must have an
        // output with a score at least as high.
        let mut input = Vec::new();
        let mut s = 12345u64;
        for _ in 0..500 {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let v = |k: u64| ((s >> k) % 20) as f32 + 0.37;
            input.push(c(v(1), v(9), v(17), v(25), ((s >> 33) % 1000) as f32));
        }
        let out = grid_nms(&input, 4.0);
        let key = |c: &Correspondence| {
            (
                (c.x0 / 4.0).floor() as i64,
                (c.y0 / 4.0).floor() as i64,
                (c.x1 / 4.0).floor() as i64,
                (c.y1 / 4.0).floor() as i64,
            )
        };
        for (i, a) in out.iter().enumerate() {
            for b in &out[i + 1..] {
                assert_ne!(key(a), key(b));
            }
        }
        for x in &input {
            let o = out.iter().find(|o| key(o) == key(x)).unwrap();
            assert!(o.score >= x.score);
        }
    }
}
