//! The bad-input corpus: every file in `tests/bad/` must be rejected by [`Mission::load`] with an
//! error that names the offending field, and never make it panic.
//!
//! Each corpus file states what it expects in its first two lines:
//!
//! ```toml
//! # expect: control.law
//! # message: unknown law "consensus"
//! ```
//!
//! `expect` is the exact [`mission::SpecError::field`]; `message` is a substring the error's
//! message must contain. Adding a case is adding a file: the test below picks it up.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use mission::{Dim, Law, Mission};

/// What a corpus file says its error must look like.
struct Expectation {
    field: String,
    message: String,
}

fn corpus_dir(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests").join(name)
}

/// The `.toml` files of a corpus directory, sorted so that failures list in a stable order.
fn toml_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("cannot list {}: {e}", dir.display()))
        .map(|entry| entry.expect("directory entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    files
}

/// Reads the `# expect:` and `# message:` header of a corpus file.
fn expectation(path: &Path, text: &str) -> Expectation {
    let mut lines = text.lines();
    let mut header = |key: &str| -> String {
        let line = lines.next().unwrap_or("");
        match line.strip_prefix(&format!("# {key}:")) {
            Some(v) => v.trim().to_string(),
            None => panic!("{}: line must be `# {key}: ...`, got {line:?}", path.display()),
        }
    };
    let field = header("expect");
    let message = header("message");
    Expectation { field, message }
}

#[test]
fn every_bad_file_is_rejected_naming_its_field() {
    let files = toml_files(&corpus_dir("bad"));
    // The corpus is the point of this test: if it vanished the loop below would pass vacuously.
    assert!(files.len() >= 50, "expected the whole bad-input corpus, found {} files", files.len());

    let mut failures = Vec::new();
    for path in &files {
        let text = std::fs::read_to_string(path).expect("readable corpus file");
        let want = expectation(path, &text);
        let name = path.file_name().unwrap_or_default().to_string_lossy();
        match catch_unwind(AssertUnwindSafe(|| Mission::load(path))) {
            Err(_) => failures.push(format!("{name}: Mission::load panicked")),
            Ok(Ok(_)) => failures.push(format!("{name}: accepted, expected an error at {}", want.field)),
            Ok(Err(e)) => {
                if e.field != want.field {
                    failures.push(format!("{name}: field {:?}, expected {:?} (error: {e})", e.field, want.field));
                }
                if !e.msg.contains(&want.message) {
                    failures.push(format!("{name}: message lacks {:?} (error: {e})", want.message));
                }
                if e.file != path.display().to_string() {
                    failures.push(format!("{name}: error names file {:?}", e.file));
                }
                if e.to_string().contains('\n') {
                    failures.push(format!("{name}: error is not one line: {e:?}"));
                }
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} bad files misbehaved:\n{}",
        failures.len(),
        files.len(),
        failures.join("\n")
    );
}

#[test]
fn a_missing_file_is_an_error_not_a_panic() {
    let path = corpus_dir("bad").join("does-not-exist.toml");
    let e = Mission::load(&path).expect_err("a missing file cannot load");
    assert_eq!(e.field, "-");
    assert!(e.msg.contains("cannot read"), "{e}");
    // The whole file's error names no field (it said `FILE: -: cannot read`).
    assert_eq!(e.to_string(), format!("{}: {}", path.display(), e.msg));
}

#[test]
fn every_good_file_loads() {
    let files = toml_files(&corpus_dir("good"));
    assert!(!files.is_empty(), "no good fixtures found");
    for path in &files {
        if let Err(e) = Mission::load(path) {
            panic!("{} should load: {e}", path.display());
        }
    }
}

#[test]
fn the_hexagon_mission_parses_into_its_values() {
    let m = Mission::load(&corpus_dir("good").join("hexagon.toml")).expect("hexagon loads");
    assert_eq!(m.name, "hexagon");
    assert_eq!(m.dim, Dim::D2);
    assert_eq!(m.n(), 6);
    assert_eq!(m.shape[1], mission::Vec3::new(0.5, 0.866, 0.0));
    assert_eq!(m.start[3], mission::Vec3::new(2.2, 1.0, 0.0));

    assert_eq!(m.controller.law, Law::Decoupled);
    let g = m.controller.gains;
    assert_eq!((g.alpha_h, g.alpha_g), (1.0, 0.5));
    // Unspecified gains take their documented default of 1/s.
    assert_eq!((g.alpha_0, g.alpha_theta, g.alpha_s, g.alpha_hd), (1.0, 1.0, 1.0, 1.0));
    assert_eq!(m.rate_hz, 50.0);
    assert!((m.dt() - 0.02).abs() < 1e-15);

    assert_eq!(m.targets.len(), 2);
    let t0 = &m.targets[0];
    assert_eq!(t0.target.centroid, mission::Vec3::new(3.0, 2.0, 0.0));
    assert!((t0.target.theta - 30f64.to_radians()).abs() < 1e-15);
    assert_eq!(t0.target.axis, mission::Vec3::z());
    assert_eq!((t0.target.scale, t0.hold_s), (1.5, 1.0));
    // The second target gives only a centroid: no rotation, unit scale, no hold.
    let t1 = &m.targets[1];
    assert_eq!((t1.target.theta, t1.target.scale, t1.hold_s), (0.0, 1.0, 0.0));

    assert_eq!(m.tolerance.shape, 0.02);
    assert!((m.tolerance.rotation - 2f64.to_radians()).abs() < 1e-15);
    assert_eq!(m.tolerance.centroid, mission::Tolerance::default().centroid);

    assert_eq!(m.world.duration_s, 30.0);
    assert_eq!(m.world.seed, 7);
    assert!(m.world.is_ideal());
    assert_eq!(m.steps(), 1500);
    assert!(m.formation().has_affine());
}

/// Regression: TOML-level errors used to name the text before `=` on the error's line as the
/// field, so a missing top-level key was reported under the file's first comment line
/// (`# expect: name`), and a missing key of a table under its header (`[[target]]`).
#[test]
fn toml_errors_name_the_dotted_field_even_when_a_header_opens_the_file() {
    let cases = [
        // A missing top-level key while the file opens with a header: still the top level.
        ("[shape]\npoints = [[0.0, 0.0], [1.0, 0.0]]\n[control]\nlaw = \"krick\"\n", "name"),
        // A missing key of the table the file opens with.
        ("[shape]\n[control]\nlaw = \"krick\"\nname = \"t\"\n", "shape.points"),
        // A comment line first: never a field.
        ("# a mission\n[shape]\npoints = 3\n", "shape.points"),
    ];
    for (text, field) in cases {
        let e = Mission::parse("inline.toml", text).expect_err("invalid mission");
        assert_eq!(e.field, field, "for {text:?}: {e}");
    }
}
