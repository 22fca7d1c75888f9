//! Scratch timing: transformer only vs transformer + upscale.
use std::time::Instant;
use mesa_core::RgbImage;
use mesa_sam::{MaskOutput, MobileSam};
use tch::Device;
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let p = std::env::args().nth(1).unwrap();
    mesa_sam::set_cpu_threads(2);
    let im = image::open(&p)?.to_rgb8();
    let (w, h) = im.dimensions();
    let img = RgbImage::from_raw(w, h, im.into_raw())?;
    let sam = MobileSam::load(None, Device::Cpu)?;
    let emb = sam.encode(&img)?;
    let ppb = 64usize;
    let mut kept_total = 0;
    let mut t_tr = Vec::new();
    let mut t_full = Vec::new();
    for b in 0..4 {
        let pts: Vec<[f64; 2]> = (0..ppb).map(|k| { let i = b * ppb + k; [((i % 32) as f64 + 0.5) * 32.0, ((i / 32) as f64 + 0.5) * 24.0] }).collect();
        let flat: Vec<f64> = pts.iter().flat_map(|p| *p).collect();
        let c = tch::Tensor::from_slice(&flat).view([ppb as i64, 1, 2]);
        let l = tch::Tensor::ones([ppb as i64, 1], (tch::Kind::Int64, Device::Cpu));
        let t = Instant::now();
        let _ = sam.decode_filtered(&emb, Some((&c, &l)), None, MaskOutput::Multi, 1e9)?;
        t_tr.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let (_, _, kept) = sam.decode_filtered(&emb, Some((&c, &l)), None, MaskOutput::Multi, 0.88)?;
        t_full.push(t.elapsed().as_secs_f64() * 1e3);
        kept_total += kept.len();
        let t = Instant::now();
        let _ = sam.decode_filtered(&emb, Some((&c, &l)), None, MaskOutput::Multi, -1e9)?;
        println!("batch {b}: transformer {:.0} ms, filtered {:.0} ms ({} kept), all-upscaled {:.0} ms", t_tr[b], t_full[b], kept.len(), t.elapsed().as_secs_f64() * 1e3);
    }
    println!("kept {kept_total}/{}", 4 * ppb);
    Ok(())
}
