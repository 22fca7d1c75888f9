//! Model card parsing (`card.json` of a similarity model folder): never panics; an accepted card
//! validates, its re-serialised JSON is accepted again, and a head of its (validated) shape runs
//! a forward pass without panicking (the shapes that used to divide by zero or fail a reshape).
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use mesa_similarity::{ModelCard, SimilarityHead};
use tch::{nn, Device, Kind, Tensor};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("fuzz/card.json");
    let Ok(card) = ModelCard::from_json_str(text, path) else {
        return;
    };
    card.validate().expect("an accepted card validates");
    let again = serde_json::to_string(&card).expect("serialises");
    ModelCard::from_json_str(&again, path).expect("its own JSON is accepted");
    // One forward of the head on a 2 × 2 patch grid (kept small: the card's area size only
    // changes the grid, which the head handles at any size).
    let h = card.head;
    if h.d_model * h.n_layers.max(1) <= 256 {
        tch::set_num_threads(1);
        let vs = nn::VarStore::new(Device::Cpu);
        let head = SimilarityHead::new(&vs.root(), h);
        let d = Tensor::ones([1, 4, h.descriptor_dim], (Kind::Float, Device::Cpu))
            / (h.descriptor_dim as f64).sqrt();
        let (_, _, sim) = tch::no_grad(|| head.activity(&d, &d, (2, 2), (2, 2), None));
        assert_eq!(sim.size(), vec![1]);
    }
});
