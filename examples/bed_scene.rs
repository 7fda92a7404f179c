//! Write the benches' bed scenes as RON files, to run them with the CLI (for
//! example to read the peak memory in the summary):
//!
//! `cargo run --release --example bed_scene -- benches/data/settled_32000.txt 2500 > bed.ron`
//! `cargo run --release --example bed_scene -- rods 2500 > rods.ron`
//! `cargo run --release --example bed_scene -- tetrahedra 2500 > tetrahedra.ron`
//! `cargo run --release --example bed_scene -- tiled:324 benches/data/settled_32000.txt 100 > bed10m.ron`
//! (324 copies of the 32 000-sphere bed: 10 368 000 spheres)

#[path = "../benches/support/beds.rs"]
mod beds;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = || -> ! {
        eprintln!(
            "usage: bed_scene (POSITIONS.txt | rods | tetrahedra | tiled:N POSITIONS.txt) [STEPS]"
        );
        std::process::exit(2)
    };
    let (what, rest) = args.split_first().unwrap_or_else(|| usage());
    let tiles = what.strip_prefix("tiled:").map(|n| {
        n.parse::<usize>()
            .unwrap_or_else(|_| panic!("tiled:N takes a number of tiles, not {n:?}"))
    });
    let (source, rest) = match tiles {
        Some(_) => rest.split_first().unwrap_or_else(|| usage()),
        None => (what, rest),
    };
    let steps = rest
        .first()
        .map_or(2500, |s| s.parse().expect("STEPS is a number"));
    let text = match tiles {
        Some(n) => beds::tiled_bed(std::path::Path::new(source), n, steps),
        None if source == "rods" => beds::rod_bed(20, 20, 20, steps),
        None if source == "tetrahedra" => beds::tetrahedron_bed(steps),
        None => beds::sphere_bed(std::path::Path::new(source), steps),
    };
    print!("{text}");
}
