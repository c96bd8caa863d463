//! A run directory of the world process: a fresh run creates its records, a resumed one
//! checks its checkpoint against the mission, then cuts the records back to it and appends.

use std::path::{Path, PathBuf};

use mission::event::EventRecord;
use mission::exit::BadInput;
use mission::Mission;

use crate::node::Checkpoint;
use crate::records::write::{self, Format, Records};

/// Why a run directory cannot be opened.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    /// Something the user must fix: a missing or invalid mission, checkpoint or directory.
    #[error("{0}")]
    Bad(#[source] BadInput),
    #[error("{what} in {}: {source}", .dir.display())]
    Io {
        what: &'static str,
        dir: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

fn bad(msg: String) -> RunDirError {
    RunDirError::Bad(BadInput(msg))
}

/// An opened run directory.
pub struct RunDir {
    pub mission: Mission,
    /// The mission file's text (served to the agents).
    pub text: String,
    pub dir: PathBuf,
    pub records: Records,
    /// The checkpoint to continue from, for a resumed run.
    pub checkpoint: Option<Checkpoint>,
    /// A resumed run with a fault schedule: the events recorded so far (its fault reports
    /// read them, and they say which faults were applied).
    pub history: Vec<EventRecord>,
}

impl RunDir {
    /// The run-directory rule of the world process (`sim-world`'s `MISSION`, `--out`,
    /// `--resume`, `--fresh`):
    /// - a mission and `--out DIR` without `--resume`, or with `--fresh`, or where DIR holds no
    ///   checkpoint yet: a fresh run there (earlier records replaced);
    /// - a mission and `--resume DIR` with `--out DIR`: continue DIR's run, which must be of
    ///   that same mission file;
    /// - `--resume DIR` alone: continue DIR's run of the mission recorded there;
    /// - anything else is bad input, said in words.
    pub fn open(
        mission: Option<&Path>,
        out: Option<&Path>,
        resume: Option<&Path>,
        fresh: bool,
    ) -> Result<RunDir, RunDirError> {
        match (mission, out, resume) {
            (Some(_), out, Some(dir)) if out != Some(dir) => {
                Err(bad("--resume DIR with a mission file needs --out DIR, the same DIR".into()))
            }
            (Some(file), Some(out), resume) if resume.is_none() || fresh || !RunDir::has_checkpoint(out) => {
                RunDir::create(file, out)
            }
            (Some(file), Some(out), Some(_)) => {
                RunDir::check_same_mission(file, out)?;
                RunDir::resume(out)
            }
            (None, _, Some(dir)) => RunDir::resume(dir),
            _ => Err(bad("give a mission file and --out DIR, or --resume DIR".into())),
        }
    }

    /// A fresh run of the mission in `file`, recorded into `out` (created; earlier records,
    /// checkpoint and summary there are replaced).
    pub fn create(file: &Path, out: &Path) -> Result<RunDir, RunDirError> {
        let mission = Mission::load(file).map_err(|e| bad(e.to_string()))?;
        let io = |what| move |source| RunDirError::Io { what, dir: out.to_path_buf(), source };
        let text = std::fs::read_to_string(file).map_err(io("reading the mission"))?;
        std::fs::create_dir_all(out).map_err(io("creating the directory"))?;
        std::fs::write(out.join(write::MISSION), &text).map_err(io("copying the mission"))?;
        let _ = std::fs::remove_file(out.join(write::CHECKPOINT));
        let _ = std::fs::remove_file(out.join(write::SUMMARY));
        let records = Records::create(out, Format::of(&mission), mission.object.is_some(), true)
            .map_err(io("creating the records"))?;
        Ok(RunDir { mission, text, dir: out.to_path_buf(), records, checkpoint: None, history: Vec::new() })
    }

    /// Whether the run recorded in `dir` is of the mission file `file` (the same text): a
    /// records directory of another mission is refused, naming both, rather than resumed in
    /// place of the mission the user gave.
    pub fn check_same_mission(file: &Path, dir: &Path) -> Result<(), RunDirError> {
        let given = std::fs::read_to_string(file).map_err(|e| bad(format!("{}: {e}", file.display())))?;
        let recorded_path = dir.join(write::MISSION);
        let recorded = std::fs::read_to_string(&recorded_path).unwrap_or_default();
        if given == recorded {
            return Ok(());
        }
        let name = |text: &str| Mission::parse("", text).map(|m| m.name).unwrap_or_else(|_| "?".into());
        Err(bad(format!(
            "{} holds a run of another mission ({}, mission {:?}) than {} (mission {:?}): give --fresh to \
             start {} afresh there (its records are replaced), or the same mission file to continue that run",
            dir.display(),
            recorded_path.display(),
            name(&recorded),
            file.display(),
            name(&given),
            file.display()
        )))
    }

    /// Whether `dir` holds a checkpoint to resume from.
    pub fn has_checkpoint(dir: &Path) -> bool {
        dir.join(write::CHECKPOINT).exists()
    }

    /// Continues the run recorded in `dir` from its last checkpoint. The checkpoint is checked
    /// against the mission first; only then are the records cut back to it (rows after it
    /// describe a state the crash lost, and a torn last line is cut too).
    pub fn resume(dir: &Path) -> Result<RunDir, RunDirError> {
        let mission_path = dir.join(write::MISSION);
        let text = std::fs::read_to_string(&mission_path)
            .map_err(|e| bad(format!("--resume {}: cannot read {}: {e}", dir.display(), mission_path.display())))?;
        let mission = Mission::parse(&mission_path.display().to_string(), &text).map_err(|e| bad(e.to_string()))?;
        let ck_path = dir.join(write::CHECKPOINT);
        let ck: Checkpoint = std::fs::read_to_string(&ck_path)
            .map_err(|e| bad(format!("--resume {}: cannot read {}: {e}", dir.display(), ck_path.display())))
            .and_then(|t| serde_json::from_str(&t).map_err(|e| bad(format!("{}: {e}", ck_path.display()))))?;
        ck.check(&mission).map_err(|e| bad(format!("{}: {e}", ck_path.display())))?;
        let io = |what| move |source| RunDirError::Io { what, dir: dir.to_path_buf(), source };
        let l = ck.lengths;
        // Every length is checked before any file is cut: a checkpoint that does not fit the
        // records (another run's, or a damaged one) must not destroy them.
        let mut cuts = vec![(write::TRAJECTORY, l.trajectory_bytes), (write::METRICS, l.metrics_bytes)];
        if let Some((pb, mb)) = l.object_bytes {
            cuts.extend([(write::OBJECT, pb), (write::OBJECT_METRICS, mb)]);
        }
        for (name, len) in &cuts {
            write::check_cut(&dir.join(name), *len)
                .map_err(|e| bad(format!("{}: does not fit {name}: {e}", ck_path.display())))?;
        }
        for (name, len) in &cuts {
            write::truncate(&dir.join(name), *len).map_err(|source| RunDirError::Io {
                what: "cutting the records back to the checkpoint",
                dir: dir.join(name),
                source,
            })?;
        }
        let torn = write::cut_torn_line(&dir.join(write::EVENTS)).unwrap_or(0);
        if torn > 0 {
            tracing::warn!(bytes = torn, "cut a torn last line off events.jsonl");
        }
        let records = Records::append(dir, Format::of(&mission), l.object_bytes.is_some())
            .map_err(io("reopening the records"))?;
        let history = match mission.faults.is_empty() {
            true => Vec::new(),
            false => crate::records::read::Events::read(&dir.join(write::EVENTS))
                .map_err(|e| bad(format!("--resume {}: {e}", dir.display())))?
                .records()
                .cloned()
                .collect(),
        };
        Ok(RunDir { mission, text, dir: dir.to_path_buf(), records, checkpoint: Some(ck), history })
    }

    /// Writes a checkpoint: the records are synced first and their lengths put in it, then it
    /// is written by rename, so it never points past what is on disk.
    pub fn checkpoint(&mut self, ck: &mut Checkpoint) -> std::io::Result<()> {
        ck.lengths = self.records.sync_lengths()?;
        write::write_json_atomic(&self.dir.join(write::CHECKPOINT), ck)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("deformo-rundir-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn missions(file: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../missions").join(file)
    }

    fn bad_input(r: Result<RunDir, RunDirError>) -> String {
        match r {
            Err(RunDirError::Bad(BadInput(m))) => m,
            Err(e) => panic!("not bad input: {e}"),
            Ok(_) => panic!("opened"),
        }
    }

    /// Every branch of the rule: fresh, resumed (of the same mission only), refused.
    #[test]
    fn a_run_directory_is_fresh_resumed_or_refused_by_one_rule() {
        let hexagon = missions("hexagon.toml");
        let square = missions("square-two-targets.toml");
        let out = temp("rule");
        // Nothing to open.
        assert!(bad_input(RunDir::open(None, Some(&out), None, false)).contains("give a mission file"));
        // --resume of another directory than --out.
        let other = temp("other");
        assert!(bad_input(RunDir::open(Some(&hexagon), Some(&out), Some(&other), false)).contains("the same DIR"));
        // --resume of a directory with no run in it.
        assert!(bad_input(RunDir::open(None, None, Some(&out), false)).contains("cannot read"));
        // --resume with the mission, but no checkpoint yet: a fresh run.
        let d = RunDir::open(Some(&hexagon), Some(&out), Some(&out), false).unwrap();
        assert!(d.checkpoint.is_none());
        assert_eq!(
            std::fs::read_to_string(out.join(write::MISSION)).unwrap(),
            std::fs::read_to_string(&hexagon).unwrap()
        );
        drop(d);
        // A checkpoint there (a damaged one: the rule, not the checkpoint, is under test): now
        // --resume continues from it, with or without the mission file, and reads it …
        std::fs::write(out.join(write::CHECKPOINT), "{").unwrap();
        assert!(RunDir::has_checkpoint(&out));
        for file in [Some(hexagon.as_path()), None] {
            let e = bad_input(RunDir::open(file, file.map(|_| out.as_path()), Some(&out), false));
            assert!(e.starts_with(&out.join(write::CHECKPOINT).display().to_string()), "{e}");
        }
        // … but not as a run of another mission file, which is named.
        let e = bad_input(RunDir::open(Some(&square), Some(&out), Some(&out), false));
        assert!(e.contains("holds a run of another mission") && e.contains("--fresh"), "{e}");
        // --fresh replaces it; so does a run without --resume.
        assert!(RunDir::open(Some(&square), Some(&out), Some(&out), true).unwrap().checkpoint.is_none());
        assert!(!RunDir::has_checkpoint(&out));
        std::fs::write(out.join(write::CHECKPOINT), "{").unwrap();
        assert!(RunDir::open(Some(&hexagon), Some(&out), None, false).unwrap().checkpoint.is_none());
        assert!(!RunDir::has_checkpoint(&out));
        let _ = std::fs::remove_dir_all(&out);
    }
}
