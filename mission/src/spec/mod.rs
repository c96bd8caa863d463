//! The mission file: TOML parsed with serde, then validated once into [`Mission`], a type that
//! cannot be wrong (the control law downstream never fails).
//!
//! Every table rejects unknown keys: a typo in a gain must not silently become the default.
//!
//! One concern per file, each using only those listed before it:
//! - [`limits`]: the upper bound of every number;
//! - `error`: [`SpecError`], the checks that build one, and where in the text a TOML error is;
//! - `fault`: the fault schedule ([`FaultSpec`]: `[[fault]]` and the text form `kill:2@5s`);
//! - `object`: the elastic object ([`ObjectSpec`], `[object]`) and its validation;
//! - `model`: the validated [`Mission`] and its parts ([`TargetSpec`], [`WorldSpec`], …);
//! - `raw`: the file's raw serde shape, and [`Mission::to_toml`], which writes it;
//! - `safety`: `[safety]`'s validation and the clearance checks (start, targets);
//! - `validate`: the one validation of that shape into a [`Mission`];
//! - `builder`: [`MissionBuilder`], a mission from typed values through the same validation;
//! - this file: reading a mission ([`Mission::load`], [`Mission::parse`]) and replacing its
//!   name or world ([`Mission::with_world_toml`], …).
//!
//! `Mission::load` is the only place this crate reads a file.

use std::path::Path;

mod builder;
mod error;
mod fault;
pub mod limits;
mod model;
mod object;
mod raw;
mod safety;
mod validate;

pub use builder::{MissionBuilder, TargetKeys};
pub use error::SpecError;
pub use fault::{FaultAction, FaultError, FaultKind, FaultSpec};
pub use model::{Mission, Predict, Prediction, Retarget, TargetSpec, Tolerance, WorldSpec};
pub use object::{ObjectKind, ObjectSpec};
pub use validate::validate_team_name;

use error::{toml_error, Ctx};
use raw::{raw_world, RawMission, RawWorld};
use validate::{validate, validate_name, validate_world};

impl Mission {
    /// Reads and validates a mission file.
    pub fn load(path: &Path) -> Result<Mission, SpecError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| SpecError {
            file: file.clone(),
            field: "-".into(),
            msg: format!("cannot read: {e}"),
        })?;
        Mission::parse(&file, &text)
    }

    /// Parses and validates mission text; `file` names it in errors.
    pub fn parse(file: &str, text: &str) -> Result<Mission, SpecError> {
        let raw: RawMission = toml::from_str(text).map_err(|e| toml_error(file, text, &e))?;
        validate(file, raw)
    }

    /// The same mission with another team name, checked as a file's `name` is.
    pub fn with_name(&self, name: &str) -> Result<Mission, SpecError> {
        validate_name(&Ctx { file: &self.label() }, name)?;
        Ok(Mission { name: name.to_string(), ..self.clone() })
    }

    /// The same mission with its `[world]` replaced by `world`, checked as a file's `[world]` is.
    pub fn with_world(&self, world: &WorldSpec) -> Result<Mission, SpecError> {
        let world = validate_world(&Ctx { file: &self.label() }, &raw_world(world))?;
        Ok(Mission { world, ..self.clone() })
    }

    /// The same mission with its `[world]` replaced by the keys of `snippet`, the body of a
    /// `[world]` table (`"duration_s = 3.0\ndelay_ms = 5"`). Keys it does not set take their
    /// defaults; unknown keys are refused. Errors name the field as in a file (`world.delay_ms`)
    /// and the line within the snippet.
    pub fn with_world_toml(&self, snippet: &str) -> Result<Mission, SpecError> {
        let file = self.label();
        let raw: RawWorld = toml::from_str(snippet).map_err(|e| {
            let mut err = toml_error(&file, snippet, &e);
            if err.field != "-" {
                err.field = format!("world.{}", err.field);
            }
            err
        })?;
        let world = validate_world(&Ctx { file: &file }, &raw)?;
        Ok(Mission { world, ..self.clone() })
    }

    /// What errors about this mission call it in place of a file name.
    fn label(&self) -> String {
        format!("mission {:?}", self.name)
    }
}
