//! Writes the OpenCV parity fixture's correspondence sets as the oracle's JSON input.
//!
//! ```text
//! cargo run -p mesa-eval --example write_pose_fixture -- /tmp/pose_pairs.json
//! .venv/bin/python tools/opencv_pose_oracle.py --input /tmp/pose_pairs.json --runs 5 --seed 0 \
//!     --output crates/mesa-eval/tests/fixtures/opencv_pose_errors.txt
//! ```
fn main() -> std::io::Result<()> {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "pose_pairs.json".into());
    let sets = mesa_eval::synthetic::parity_fixture_sets();
    std::fs::write(&out, mesa_eval::synthetic::oracle_json(&sets))?;
    eprintln!("wrote {} pairs to {out}", sets.len());
    Ok(())
}
