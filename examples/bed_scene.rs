//! Write the benches' bed scenes as RON files, to run them with the CLI (for
//! example to read the peak memory in the summary):
//!
//! `cargo run --release --example bed_scene -- benches/data/settled_32000.txt 2500 > bed.ron`
//! `cargo run --release --example bed_scene -- rods 2500 > rods.ron`

#[path = "../benches/support/beds.rs"]
mod beds;

fn main() {
    let mut args = std::env::args().skip(1);
    let what = args.next().unwrap_or_else(|| {
        eprintln!("usage: bed_scene (POSITIONS.txt | rods) [STEPS]");
        std::process::exit(2)
    });
    let steps = args
        .next()
        .map_or(2500, |s| s.parse().expect("STEPS is a number"));
    let text = if what == "rods" {
        beds::rod_bed(20, 20, 20, steps)
    } else {
        beds::sphere_bed(std::path::Path::new(&what), steps)
    };
    print!("{text}");
}
