//! Fuzzing the scene parser and validator with mutated scenes: any input
//! must give a built simulation or a located error, never a panic, an abort
//! or a hang. Seeds are the shipped scenes and one with every section; the
//! mutations cut, duplicate and insert text, and put extreme numbers and
//! other names in place of tokens. `SPHERODEM_FUZZ_CASES=N` runs N cases
//! (default 1500, a fixed budget for CI). Inputs the fuzzer found
//! interesting live in `tests/fuzz_corpus/` and replay below.

use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use spherodem::scene::SceneFile;
use spherodem::sim::SimulationBuilder;

/// A scene that uses every section, explicit particles included.
const FULL: &str = r#"(
    seed: 3,
    gravity: (0.0, 0.0, -9.81),
    time_step: Seconds(1e-6),
    end: Steps(5),
    max_overlap: 5e-5,
    on_overlap: Warn,
    force_law: "hertz_mindlin",
    materials: [
        (name: "steel", density: 7800.0, law: (young: 2e8, poisson: 0.3, restitution: 0.6, friction: 0.4)),
        (name: "wall", density: 1000.0, law: (young: 2e8, poisson: 0.3, restitution: 0.6, friction: 0.4)),
    ],
    species: [
        (name: "ball", material: "steel", shape: Sphere(radius: 0.001)),
        (name: "rod", material: "steel", shape: Regular(kind: Segment, l: 0.003, radius: 0.0005)),
        (name: "chip", material: "steel", shape: Vertices(vertices: [(0.0, 0.0, 0.0), (0.001, 0.0, 0.0), (0.0, 0.001, 0.0), (0.0, 0.0, 0.001)], radius: 0.0004)),
    ],
    wall_material: "wall",
    particles: [
        (species: "ball", position: (0.0, 0.0, 0.002), velocity: (0.0, 0.0, -0.1)),
        (species: "rod", position: (0.004, 0.0, 0.005), orientation: (1.0, 0.0, 0.0, 0.0), angular_velocity: (0.0, 1.0, 0.0)),
    ],
    sources: [
        (region: Box(min: (-0.004, -0.004, 0.01), max: (0.004, 0.004, 0.02)), rate: 1000.0, count: 5,
         mix: [("ball", 1.0), ("chip", 2.0)], start: 0.0),
    ],
    walls: [Box(min: (-0.01, -0.01, 0.0), max: (0.01, 0.01, 0.05)), Plane(point: (0.0, 0.0, 0.0), normal: (0.0, 0.0, 1.0))],
    broad_phase: Grid(skin: 0.0001),
    output: (every: 2, trace: [0, 1], color: Speed, checkpoint: (path: "x.ckpt", every: 3)),
)"#;

fn seeds() -> Vec<String> {
    let mut out = vec![FULL.to_string()];
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "ron"))
        .collect();
    paths.sort();
    out.extend(paths.iter().map(|p| std::fs::read_to_string(p).unwrap()));
    out
}

/// Numbers that break naive code.
const EXTREMES: &[&str] = &[
    "0",
    "-0.0",
    "-1",
    "1e-320",
    "1e-300",
    "1e308",
    "1e309",
    "-1e309",
    "NaN",
    "inf",
    "-inf",
    "18446744073709551615",
    "18446744073709551616",
    "4294967296",
    "65536",
    "1e12",
    "1e-12",
    "0.5",
    "3",
    "-3e5",
    "1e30",
];

/// A fragment a mutation may insert.
const FRAGMENTS: &[&str] = &[
    "(",
    ")",
    "[",
    "]",
    ",",
    ":",
    "\"",
    "Some(",
    "None",
    "()",
    "[]",
    "\"ball\"",
    "Sphere(radius: 1.0)",
    "Grid()",
    "Triangulation()",
    "AllPairs",
    "Critical(2.0)",
    "Steps(0)",
    "Time(-1.0)",
    "//",
    "/*",
    "\u{0}",
    "é",
    "\n",
    "r#\"",
    "(1.0, 2.0)",
    "(0.0, 0.0, 0.0)",
    "Cylinder(centre: (0.0, 0.0), radius: 0.0)",
];

#[derive(Debug, Clone)]
enum Mutation {
    /// Delete `len` bytes at a fraction of the text.
    Cut(f64, usize),
    /// Insert a fragment.
    Insert(f64, usize),
    /// Duplicate `len` bytes at a fraction of the text.
    Duplicate(f64, usize),
    /// Replace the k-th number by an extreme value.
    Number(usize, usize),
    /// Replace the k-th number by an extreme value and the one `gap` later
    /// by its negation (far-flung coordinates, inverted ranges).
    Pair(usize, usize, usize),
    /// Replace the k-th identifier or string by the m-th one.
    Name(usize, usize),
    /// Keep only a prefix.
    Truncate(f64),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (0.0..1.0, 1usize..40).prop_map(|(a, n)| Mutation::Cut(a, n)),
        (0.0..1.0, 0..FRAGMENTS.len()).prop_map(|(a, k)| Mutation::Insert(a, k)),
        (0.0..1.0, 1usize..200).prop_map(|(a, n)| Mutation::Duplicate(a, n)),
        (0usize..400, 0..EXTREMES.len()).prop_map(|(k, m)| Mutation::Number(k, m)),
        (0usize..400, 1usize..12, 0..EXTREMES.len()).prop_map(|(k, g, m)| Mutation::Pair(k, g, m)),
        (0usize..400, 0usize..400).prop_map(|(k, m)| Mutation::Name(k, m)),
        (0.0..1.0).prop_map(Mutation::Truncate),
        // Weight the token-level mutations: they reach the validator.
        (0usize..400, 0..EXTREMES.len()).prop_map(|(k, m)| Mutation::Number(k, m)),
        (0usize..400, 0..EXTREMES.len()).prop_map(|(k, m)| Mutation::Number(k, m)),
    ]
}

/// Byte ranges of the tokens of `text` for which `want` holds, a token
/// being a run of characters for which `part` holds.
fn tokens(
    text: &str,
    part: impl Fn(char) -> bool,
    want: impl Fn(&str) -> bool,
) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, c) in text
        .char_indices()
        .chain(std::iter::once((text.len(), ' ')))
    {
        match (start, part(c)) {
            (None, true) => start = Some(i),
            (Some(s), false) => {
                if want(&text[s..i]) {
                    out.push((s, i));
                }
                start = None;
            }
            _ => {}
        }
    }
    out
}

fn at(text: &str, fraction: f64) -> usize {
    let mut i = ((text.len() as f64) * fraction) as usize;
    while !text.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// `text` with its k-th numbers (counted modulo their number) replaced.
fn replace_numbers(text: &str, by: &[(usize, String)]) -> String {
    let numeric = |c: char| c.is_ascii_digit() || ".eE-+".contains(c);
    let found = tokens(text, numeric, |t| t.chars().any(|c| c.is_ascii_digit()));
    if found.is_empty() {
        return text.to_string();
    }
    let mut picked: Vec<(usize, &str)> = by
        .iter()
        .map(|(k, v)| (k % found.len(), v.as_str()))
        .collect();
    picked.sort_by_key(|p| std::cmp::Reverse(p.0));
    picked.dedup_by_key(|p| p.0);
    let mut out = text.to_string();
    for (k, v) in picked {
        let (s, e) = found[k];
        out.replace_range(s..e, v);
    }
    out
}

fn apply(text: &str, m: &Mutation) -> String {
    let clamp = |i: usize| {
        let mut i = i.min(text.len());
        while !text.is_char_boundary(i) {
            i -= 1;
        }
        i
    };
    match *m {
        Mutation::Cut(a, n) => {
            let s = at(text, a);
            format!("{}{}", &text[..s], &text[clamp(s + n)..])
        }
        Mutation::Insert(a, k) => {
            let s = at(text, a);
            format!("{}{}{}", &text[..s], FRAGMENTS[k], &text[s..])
        }
        Mutation::Duplicate(a, n) => {
            let s = at(text, a);
            let e = clamp(s + n);
            format!("{}{}", &text[..e], &text[s..])
        }
        Mutation::Number(k, v) => replace_numbers(text, &[(k, EXTREMES[v].to_string())]),
        Mutation::Pair(k, gap, v) => {
            let x = EXTREMES[v];
            let negated = x
                .strip_prefix('-')
                .map_or_else(|| format!("-{x}"), str::to_string);
            replace_numbers(text, &[(k, x.to_string()), (k + gap, negated)])
        }
        Mutation::Name(k, m) => {
            let word = |c: char| c.is_alphanumeric() || c == '_' || c == '"';
            let found = tokens(text, word, |t| {
                t.starts_with(|c: char| c.is_alphabetic() || c == '"')
            });
            if found.is_empty() {
                return text.to_string();
            }
            let (s, e) = found[k % found.len()];
            let (s2, e2) = found[m % found.len()];
            format!("{}{}{}", &text[..s], &text[s2..e2], &text[e..])
        }
        Mutation::Truncate(a) => text[..at(text, a)].to_string(),
    }
}

/// Parse and build `text` on another thread: `Err` with what went wrong if
/// it panicked or took longer than `limit`; `Ok(Some(message))` for a scene
/// error, `Ok(None)` for a valid scene.
fn check(text: String, limit: Duration) -> Result<Option<String>, String> {
    let (tx, rx) = mpsc::channel();
    let _ = std::thread::spawn(move || {
        let outcome =
            std::panic::catch_unwind(|| match SceneFile::parse(Path::new("fuzz.ron"), &text) {
                Err(e) => Some(e.to_string()),
                Ok(file) => SimulationBuilder::default()
                    .build(&file)
                    .err()
                    .map(|e| e.to_string()),
            });
        let _ = tx.send(outcome);
    });
    match rx.recv_timeout(limit) {
        Ok(Ok(outcome)) => Ok(outcome),
        Ok(Err(panic)) => Err(panicked(panic.as_ref())),
        Err(_) => Err(format!("no answer within {limit:?}: a hang")),
    }
}

/// What a caught panic said.
fn panicked(panic: &(dyn std::any::Any + Send)) -> String {
    let message = panic
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_default();
    format!("panicked: {message}")
}

/// Every error names the file, a line and a column.
fn located(message: &str) -> bool {
    let mut parts = message.splitn(4, ':');
    parts.next() == Some("fuzz.ron")
        && parts.next().is_some_and(|l| l.parse::<usize>().is_ok())
        && parts.next().is_some_and(|c| c.parse::<usize>().is_ok())
}

#[test]
fn mutated_scenes_never_crash() {
    let cases = std::env::var("SPHERODEM_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1500);
    let seeds = seeds();
    let mut runner = TestRunner::new(Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    });
    let strategy = (0..seeds.len(), proptest::collection::vec(mutation(), 1..6));
    let (valid, refused) = (Cell::new(0u32), Cell::new(0u32));
    runner
        .run(&strategy, |(seed, mutations)| {
            let text = mutations
                .iter()
                .fold(seeds[seed].clone(), |t, m| apply(&t, m));
            match check(text.clone(), Duration::from_secs(20)) {
                Ok(None) => valid.set(valid.get() + 1),
                Ok(Some(message)) => {
                    refused.set(refused.get() + 1);
                    prop_assert!(
                        located(&message),
                        "unlocated error {message:?} for:\n{text}"
                    );
                }
                Err(what) => prop_assert!(false, "{what} on:\n{text}"),
            }
            Ok(())
        })
        .unwrap();
    let (valid, refused) = (valid.get(), refused.get());
    println!("{cases} mutated scenes: {valid} valid, {refused} refused with a located error");
    assert!(
        valid > 0 && refused > 0,
        "the mutations reach both outcomes"
    );
}

#[test]
fn corpus_replays() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz_corpus");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let text = String::from_utf8_lossy(&std::fs::read(&path).unwrap()).into_owned();
        match check(text, Duration::from_secs(20)) {
            Ok(Some(message)) => assert!(located(&message), "{}: {message}", path.display()),
            Ok(None) => {}
            Err(what) => panic!("{}: {what}", path.display()),
        }
        n += 1;
    }
    assert!(n > 0, "no corpus in {}", dir.display());
}

/// Where the numbers of `text` are: byte ranges of the tokens that start
/// with a digit (or a sign and a digit), outside comments.
fn numbers(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'/' && b.get(i + 1) == Some(&b'/') {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
            continue;
        }
        let starts =
            b[i].is_ascii_digit() || (b[i] == b'-' && b.get(i + 1).is_some_and(u8::is_ascii_digit));
        let inside_word = i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if starts && !inside_word {
            let start = i;
            i += 1;
            while i < b.len()
                && (b[i].is_ascii_digit()
                    || matches!(b[i], b'.' | b'e' | b'E' | b'_')
                    || (matches!(b[i], b'-' | b'+') && matches!(b[i - 1], b'e' | b'E')))
            {
                i += 1;
            }
            out.push((start, i));
        } else {
            i += 1;
        }
    }
    out
}

/// Every number of every shipped scene, one at a time, set to each
/// extreme: the scene is refused with a located error, or it builds and
/// its first steps end in a reported failure or in a finite state with a
/// finite energy. Never a panic, a hang or a quiet overflow.
#[test]
fn every_number_at_every_extreme() {
    const EXTREMES: [&str; 13] = [
        "0.0",
        "-0.0",
        "1e-300",
        "-1e-300",
        "1e154",
        "-1e154",
        "1e200",
        "1e308",
        "-1e308",
        "inf",
        "NaN",
        "18446744073709551615",
        "1e25",
    ];
    let (mut tried, mut ran, mut refused) = (0, 0, 0);
    for seed in seeds() {
        for (start, end) in numbers(&seed) {
            for value in EXTREMES {
                let text = format!("{}{value}{}", &seed[..start], &seed[end..]);
                tried += 1;
                let outcome = run_briefly(text.clone(), Duration::from_secs(30));
                match outcome {
                    Ok(Some(message)) => {
                        refused += 1;
                        assert!(
                            located(&message) || message.starts_with("step "),
                            "unlocated error {message:?} with {value} at {start}:\n{text}"
                        );
                    }
                    Ok(None) => ran += 1,
                    Err(what) => panic!("{what} with {value} at byte {start} of:\n{text}"),
                }
            }
        }
    }
    println!("{tried} scenes: {ran} ran, {refused} refused or stopped with a message");
    assert!(
        tried > 1000 && ran > 0 && refused > 0,
        "{tried} cases, {ran} ran"
    );
}

/// Build `text` and run it 3 steps on another thread: `Ok(Some(message))`
/// for a scene error or a run's failure, `Ok(None)` for a run that ended
/// with a finite state and energy, `Err` for a panic, a hang or a finite
/// run with non-finite numbers.
fn run_briefly(text: String, limit: Duration) -> Result<Option<String>, String> {
    let (tx, rx) = mpsc::channel();
    let _ = std::thread::spawn(move || {
        let outcome = std::panic::catch_unwind(|| {
            let file = match SceneFile::parse(Path::new("fuzz.ron"), &text) {
                Err(e) => return Ok(Some(e.to_string())),
                Ok(f) => f,
            };
            let mut sim = match SimulationBuilder::default().build(&file) {
                Err(e) => return Ok(Some(e.to_string())),
                Ok(s) => s,
            };
            if let Err(f) = sim.run(Some(3)) {
                return Ok(Some(f.to_string()));
            }
            let b = sim.particles();
            let finite = b.position.iter().all(|x| x.is_finite())
                && b.velocity.iter().all(|v| v.is_finite())
                && b.angular_velocity.iter().all(|w| w.is_finite())
                && sim.kinetic_energy().is_finite();
            if finite {
                Ok(None)
            } else {
                Err("a run ended without failure on a non-finite state or energy".to_string())
            }
        });
        let _ = tx.send(outcome);
    });
    match rx.recv_timeout(limit) {
        Ok(Ok(outcome)) => outcome,
        Ok(Err(panic)) => Err(panicked(panic.as_ref())),
        Err(_) => Err(format!("no answer within {limit:?}: a hang")),
    }
}
