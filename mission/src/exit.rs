//! Exit statuses shared by every binary of the project: 0 success, 2 bad input (something
//! the user must fix: the message names the file, the field or the option), 1 anything else.

use std::error::Error;

use crate::spec::{FaultError, SpecError};

/// An error the user must fix (exit status 2). Libraries that can fail on user input give
/// this as the `source` of their error, so the binaries' one mapping finds it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

/// The exit status for an error: 2 if anything in its chain is the user's to fix (a
/// [`BadInput`], a mission file's [`SpecError`], a [`FaultError`]), else 1.
pub fn status_of(err: &(dyn Error + 'static)) -> u8 {
    let mut e: Option<&(dyn Error + 'static)> = Some(err);
    while let Some(x) = e {
        if x.is::<BadInput>() || x.is::<SpecError>() || x.is::<FaultError>() {
            return 2;
        }
        e = x.source();
    }
    1
}

/// The exit status for an error and the one line to print for it: the user's errors by their
/// own message (it names the file, field or option), the others with every cause, `: `-joined.
pub fn describe(err: &(dyn Error + 'static)) -> (u8, String) {
    let status = status_of(err);
    let mut msg = err.to_string();
    if status == 1 {
        let mut e = err.source();
        while let Some(x) = e {
            let s = x.to_string();
            if !msg.ends_with(&s) {
                msg = format!("{msg}: {s}");
            }
            e = x.source();
        }
    }
    (status, msg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("opening the session")]
    struct Outer(#[source] BadInput);

    #[test]
    fn bad_input_anywhere_in_the_chain_is_status_2() {
        assert_eq!(status_of(&BadInput("x".into())), 2);
        assert_eq!(status_of(&Outer(BadInput("port in use".into()))), 2);
        assert_eq!(status_of(&std::io::Error::other("disk")), 1);
    }
}
