//! Stub.
use super::Options;
use anyhow::Result;
use std::path::Path;
pub struct Results;
impl Results {
    pub fn summary(&self) -> Vec<String> {
        vec![]
    }
}
pub fn run(_opts: &Options, _dir: &Path) -> Result<Results> {
    Ok(Results)
}
