//! COCO RLE parsing: compressed strings with arbitrary sizes, and whole JSON documents.
//! Never panics; whatever decodes re-encodes to the same mask.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mesa_masks::{load_bytes, LoadOptions, Rle};

fuzz_target!(|data: &[u8]| {
    if data.len() >= 2 {
        let (h, w) = (data[0] as u32 % 64, data[1] as u32 % 64);
        let s = String::from_utf8_lossy(&data[2..]);
        if let Ok(rle) = Rle::from_compressed_str(h, w, &s) {
            let mask = rle.decode().expect("a validated RLE decodes");
            assert_eq!(mask.pixel_count(), rle.area());
            let again = Rle::encode(&mask);
            assert_eq!(again.decode().expect("re-encoded RLE decodes"), mask);
            let s2 = again.to_compressed_string();
            assert_eq!(
                Rle::from_compressed_str(h, w, &s2).expect("own string parses"),
                again
            );
        }
    }
    // The same bytes as a mask file (COCO JSON when they look like JSON).
    let _ = load_bytes(
        std::path::Path::new("fuzz.json"),
        data,
        &LoadOptions::default(),
    );
});
