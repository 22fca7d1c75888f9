//! `tools/megadepth_pairs.py` turns a LoFTR MegaDepth scene-info npz (pickled object arrays)
//! into SuperGlue pair lines that `load_superglue_pairs` reads with the right K and T_1←0.
//! Runs when the project venv has numpy (skips loudly otherwise).

use std::process::Command;

use mesa_eval::datasets::load_superglue_pairs;
use mesa_eval::geometry::{Mat3, RigidTransform};

#[test]
fn scene_info_npz_becomes_pairs_with_the_relative_pose() {
    let Some(py) = mesa_testkit::require_python_modules(&["numpy"]) else {
        return;
    };
    let dir = std::env::temp_dir().join(format!("mesa-megadepth-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let npz = dir.join("scene.npz");
    // Three images, camera-from-world poses: identity; rotation about y by 0.1 rad + shift;
    // pairs (0, 1) and (1, 2). Object arrays exactly as LoFTR stores them.
    let script = format!(
        r#"
import numpy as np
c, s = np.cos(0.1), np.sin(0.1)
p0 = np.eye(4)
p1 = np.array([[c, 0, s, 0.5], [0, 1, 0, 0.0], [-s, 0, c, 0.1], [0, 0, 0, 1]])
p2 = np.eye(4); p2[:3, 3] = [0.0, 0.2, 0.0]
def obj(items):
    a = np.empty(len(items), dtype=object)
    for i, x in enumerate(items): a[i] = x
    return a
K = np.array([[500.0, 0, 320], [0, 510.0, 240], [0, 0, 1]])
np.savez(r"{npz}",
    image_paths=obj(["Undistorted_SfM/0015/images/a.jpg", "Undistorted_SfM/0015/images/b.jpg", "Undistorted_SfM/0015/images/c.jpg"]),
    depth_paths=obj([None, None, None]),
    intrinsics=obj([K, K * [[1], [1], [1]], K]),
    poses=obj([p0, p1, p2]),
    pair_infos=obj([((0, 1), 0.5, None), ((1, 2), 0.4, None)]))
"#,
        npz = npz.display()
    );
    let o = Command::new(&py).args(["-c", &script]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = Command::new(&py)
        .arg(mesa_testkit::project_root().join("tools/megadepth_pairs.py"))
        .arg(&npz)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let list = dir.join("pairs.txt");
    std::fs::write(&list, &o.stdout).unwrap();
    let pairs = load_superglue_pairs(&list, &dir).unwrap();
    assert_eq!(pairs.len(), 2);
    let k = pairs[0].k0.unwrap();
    assert_eq!((k.fx, k.fy, k.cx, k.cy), (500.0, 510.0, 320.0, 240.0));
    assert!(pairs[0]
        .image1
        .ends_with("Undistorted_SfM/0015/images/b.jpg"));
    // Pair (0, 1): T_1←0 = p1 · p0⁻¹ = p1.
    let t = pairs[0].cam1_from_cam0.unwrap();
    let (c, s) = (0.1f64.cos(), 0.1f64.sin());
    let want = RigidTransform::new(
        Mat3([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]),
        [0.5, 0.0, 0.1],
    );
    for r in 0..3 {
        assert!((t.translation[r] - want.translation[r]).abs() < 1e-12);
        for q in 0..3 {
            assert!((t.rotation.0[r][q] - want.rotation.0[r][q]).abs() < 1e-12);
        }
    }
    // Pair (1, 2): T = p2 · p1⁻¹; applying it to camera 1's centre gives camera 2's view of it.
    let t12 = pairs[1].cam1_from_cam0.unwrap();
    let centre1_in_world = want.inverse().apply([0.0, 0.0, 0.0]);
    let seen_by_2 = t12.apply(want.apply(centre1_in_world));
    let direct = [
        centre1_in_world[0],
        centre1_in_world[1] + 0.2,
        centre1_in_world[2],
    ];
    for r in 0..3 {
        assert!(
            (seen_by_2[r] - direct[r]).abs() < 1e-12,
            "{seen_by_2:?} vs {direct:?}"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}
