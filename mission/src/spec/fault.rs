//! The fault schedule: what `[[fault]]` entries (and the text form `kill:2@5s`) say, checked
//! against a team, and the action names the events carry.

use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// A fault of the `[[fault]]` list (or of the text form): `action` at `at_s` seconds after the
/// world starts stepping (simulated seconds in `mission simulate`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultSpec {
    pub at_s: f64,
    pub action: FaultAction,
}

/// A fault that cannot be: an unknown action, a missing or extra robot, a time that is not
/// one, a schedule out of order. The message names the fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct FaultError(pub String);

/// The name of a fault action, as written in mission files, in the text form and in events.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    Kill,
    Restart,
    Stop,
    Cont,
    KillWorld,
    ResumeWorld,
}

impl FaultKind {
    pub const ALL: [FaultKind; 6] = [
        FaultKind::Kill,
        FaultKind::Restart,
        FaultKind::Stop,
        FaultKind::Cont,
        FaultKind::KillWorld,
        FaultKind::ResumeWorld,
    ];

    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Kill => "kill",
            FaultKind::Restart => "restart",
            FaultKind::Stop => "stop",
            FaultKind::Cont => "cont",
            FaultKind::KillWorld => "kill-world",
            FaultKind::ResumeWorld => "resume-world",
        }
    }

    pub fn from_name(name: &str) -> Option<FaultKind> {
        FaultKind::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Whether the action is about one robot (the world faults are not).
    pub fn needs_robot(self) -> bool {
        !matches!(self, FaultKind::KillWorld | FaultKind::ResumeWorld)
    }
}

/// What a fault does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultAction {
    /// SIGKILL agent i.
    Kill(u32),
    /// Start agent i again (same id).
    Restart(u32),
    /// SIGSTOP agent i (it hangs).
    Stop(u32),
    /// SIGCONT agent i.
    Cont(u32),
    /// SIGKILL the world (a process fault: `mission run` only).
    KillWorld,
    /// Start the world again with `--resume`.
    ResumeWorld,
}

impl FaultAction {
    /// The action `kind` on `robot`; errors say what is missing or extra.
    pub fn new(kind: FaultKind, robot: Option<u32>) -> Result<FaultAction, FaultError> {
        match (kind.needs_robot(), robot) {
            (true, None) => return Err(FaultError(format!("action {:?} needs a robot", kind.name()))),
            (false, Some(r)) => return Err(FaultError(format!("action {:?} takes no robot, got {r}", kind.name()))),
            _ => {}
        }
        let r = robot.unwrap_or(0);
        Ok(match kind {
            FaultKind::Kill => FaultAction::Kill(r),
            FaultKind::Restart => FaultAction::Restart(r),
            FaultKind::Stop => FaultAction::Stop(r),
            FaultKind::Cont => FaultAction::Cont(r),
            FaultKind::KillWorld => FaultAction::KillWorld,
            FaultKind::ResumeWorld => FaultAction::ResumeWorld,
        })
    }

    pub fn kind(&self) -> FaultKind {
        match self {
            FaultAction::Kill(_) => FaultKind::Kill,
            FaultAction::Restart(_) => FaultKind::Restart,
            FaultAction::Stop(_) => FaultKind::Stop,
            FaultAction::Cont(_) => FaultKind::Cont,
            FaultAction::KillWorld => FaultKind::KillWorld,
            FaultAction::ResumeWorld => FaultKind::ResumeWorld,
        }
    }

    pub fn name(&self) -> &'static str {
        self.kind().name()
    }

    pub fn robot(&self) -> Option<u32> {
        match *self {
            FaultAction::Kill(i) | FaultAction::Restart(i) | FaultAction::Stop(i) | FaultAction::Cont(i) => Some(i),
            _ => None,
        }
    }
}

impl FaultSpec {
    /// Parses the text form (what `mission run --fault` takes): `kill:2@5s`, `restart:2@12s`,
    /// `stop:4@3s`, `cont:4@7s`, `kill-world@9s`, `resume-world@11s` (the `s` is optional).
    pub fn parse(spec: &str) -> Result<FaultSpec, FaultError> {
        let (what, at) = spec
            .split_once('@')
            .ok_or_else(|| FaultError(format!("fault {spec:?}: expected ACTION[:ROBOT]@SECONDS")))?;
        let at_s: f64 = at
            .trim_end_matches('s')
            .parse()
            .ok()
            .filter(|x: &f64| x.is_finite() && *x >= 0.0)
            .ok_or_else(|| FaultError(format!("fault {spec:?}: {at:?} is not a time in seconds ≥ 0")))?;
        let (name, robot) = match what.split_once(':') {
            Some((n, r)) => {
                (n, Some(r.parse::<u32>().map_err(|_| FaultError(format!("fault {spec:?}: {r:?} is not a robot id")))?))
            }
            None => (what, None),
        };
        let kind =
            FaultKind::from_name(name).ok_or_else(|| FaultError(format!("fault {spec:?}: {}", unknown_fault(name))))?;
        let action = FaultAction::new(kind, robot).map_err(|e| FaultError(format!("fault {spec:?}: {e}")))?;
        Ok(FaultSpec { at_s, action })
    }

    /// Checks robot ids against a team of `n` and that a schedule (sorted by time) makes sense
    /// in order: the world is killed only while up, resumed only while down.
    /// Checks a schedule (sorted by time) against a mission of `n` robots that lasts
    /// `duration_s`: robots in range, the world killed before it is resumed, and no fault after
    /// the end (it could never fire, and a fault must be applied or refused, never dropped).
    pub fn validate_schedule(faults: &[FaultSpec], n: usize, duration_s: f64) -> Result<(), FaultError> {
        let mut world_dead = false;
        for f in faults {
            if f.at_s > duration_s {
                return Err(FaultError(format!(
                    "fault {}@{}s is after the end of the mission (duration_s = {duration_s}): it could never fire",
                    f.action.name(),
                    f.at_s
                )));
            }
            if let Some(i) = f.action.robot() {
                if i as usize >= n {
                    return Err(FaultError(format!(
                        "fault {}:{i}@{}s: robot {i} is outside the mission's 0..{}",
                        f.action.name(),
                        f.at_s,
                        n - 1
                    )));
                }
            }
            match f.action {
                FaultAction::KillWorld if world_dead => {
                    return Err(FaultError(format!("kill-world@{}s: the world is already down", f.at_s)))
                }
                FaultAction::ResumeWorld if !world_dead => {
                    return Err(FaultError(format!("resume-world@{}s: the world is not down", f.at_s)))
                }
                FaultAction::KillWorld => world_dead = true,
                FaultAction::ResumeWorld => world_dead = false,
                _ => {}
            }
        }
        Ok(())
    }
}

pub(super) fn unknown_fault(name: &str) -> String {
    let names: Vec<&str> = FaultKind::ALL.iter().map(|k| k.name()).collect();
    format!("unknown action {name:?}; expected one of {}", names.join(", "))
}

/// The text form, as [`FaultSpec::parse`] reads it (`"kill:2@5s".parse::<FaultSpec>()`).
impl FromStr for FaultSpec {
    type Err = FaultError;

    fn from_str(s: &str) -> Result<FaultSpec, FaultError> {
        FaultSpec::parse(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_documented_forms_and_rejects_the_rest() {
        assert_eq!(FaultSpec::parse("kill:2@5s").unwrap(), FaultSpec { at_s: 5.0, action: FaultAction::Kill(2) });
        assert_eq!(
            FaultSpec::parse("resume-world@11").unwrap(),
            FaultSpec { at_s: 11.0, action: FaultAction::ResumeWorld }
        );
        assert_eq!(FaultSpec::parse("cont:4@7.5s").unwrap().action, FaultAction::Cont(4));
        for bad in ["kill@5s", "kill:x@5s", "boom:1@2s", "kill:1", "kill:1@-3s", "kill-world:2@1s"] {
            assert!(FaultSpec::parse(bad).is_err(), "{bad} should be rejected");
        }
        let p = |s| FaultSpec::parse(s).unwrap();
        assert!(FaultSpec::validate_schedule(&[p("kill-world@1"), p("kill-world@2")], 3, 10.0).is_err());
        assert!(FaultSpec::validate_schedule(&[p("kill:5@1")], 3, 10.0).is_err());
        assert!(FaultSpec::validate_schedule(&[p("resume-world@1")], 3, 10.0).is_err());
        assert!(FaultSpec::validate_schedule(&[p("kill-world@1"), p("resume-world@2"), p("kill:2@3")], 3, 10.0).is_ok());
        let late = FaultSpec::validate_schedule(&[p("kill:2@12")], 3, 10.0).unwrap_err();
        assert!(late.to_string().contains("after the end of the mission"), "{late}");
        assert_eq!("kill:2@5s".parse::<FaultSpec>(), FaultSpec::parse("kill:2@5s"));
        for k in FaultKind::ALL {
            assert_eq!(FaultKind::from_name(k.name()), Some(k));
            assert_eq!(serde_json::to_value(k).unwrap(), k.name());
        }
    }
}
