//! The ORB-like keypoints and descriptors of one image, as CSV on standard
//! output (`x,y,level,angle_deg,response,descriptor`; level-0 pixels,
//! descriptor as 64 hex digits), for `scripts/orb_check.py`, which compares
//! them with OpenCV's ORB on the same keypoints.
//!
//! `cargo run --release --example orb_keypoints -- IMAGE [N_FEATURES]`

use waymark::frontend::image::Gray;
use waymark::frontend::orb::{detect_and_describe, OrbOptions};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(path) = args.get(1) else {
        eprintln!("usage: orb_keypoints IMAGE [N_FEATURES]");
        std::process::exit(2);
    };
    let img = match image::open(path) {
        Ok(i) => Gray::from_image(&i),
        Err(e) => {
            eprintln!("{path}: {e}");
            std::process::exit(1);
        }
    };
    let mut o = OrbOptions::default();
    if let Some(n) = args.get(2).and_then(|n| n.parse().ok()) {
        o.n_features = n;
    }
    let (kps, descs) = detect_and_describe(&img, &o);
    println!("x,y,level,angle_deg,response,descriptor");
    for (k, d) in kps.iter().zip(&descs) {
        println!("{},{},{},{},{},{}", k.uv.x, k.uv.y, k.level, k.angle.to_degrees(), k.response, d.to_hex());
    }
}
