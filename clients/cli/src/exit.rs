//! Exit statuses of `lfd`: one per kind of outcome, so that a script can tell
//! a mistake in its own command from a server that is down, and a plan that
//! failed its own verification from both.
//!
//! | status | meaning | what to do |
//! |---|---|---|
//! | 0 | success; also a failed plan under `--allow-failed`, and every moving-scenario run (its figures tell what happened) | — |
//! | 1 | usage or input error: bad arguments, an unreadable or malformed file, or a request the server refused as wrong (`INVALID_ARGUMENT`, `NOT_FOUND`, `ALREADY_EXISTS`, `FAILED_PRECONDITION`, `OUT_OF_RANGE`, `RESOURCE_EXHAUSTED`, `UNAUTHENTICATED`, permission denied) | fix the command or its input; the message names the problem |
//! | 2 | server or connection error: no server at the address, or it failed (`UNAVAILABLE`, `DEADLINE_EXCEEDED`, `ABORTED`, `INTERNAL`, `UNKNOWN`, `UNIMPLEMENTED`, `DATA_LOSS`, `CANCELLED`) | check `--server` / the server's log; retrying may help |
//! | 3 | planned, but the plan failed its own verification (collision within the margin, or the goal missed); the reason is printed on stderr, and with `--json` the result is still printed on stdout | change the scene or the request, or pass `--allow-failed` to exit 0 |
use std::fmt;

/// How `lfd` ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// 0: done.
    Success,
    /// 1: the command, a file or the request is wrong.
    Input,
    /// 2: the server cannot be reached or failed.
    Server,
    /// 3: a plan was made but failed its own verification.
    Unverified,
}

impl Exit {
    /// The process exit status.
    pub fn code(self) -> i32 {
        match self {
            Exit::Success => 0,
            Exit::Input => 1,
            Exit::Server => 2,
            Exit::Unverified => 3,
        }
    }
}

/// Exit status of a gRPC error: the caller's mistake (1) or the server's (2).
pub fn of_status(code: tonic::Code) -> Exit {
    use tonic::Code::*;
    match code {
        Ok => Exit::Success,
        InvalidArgument | NotFound | AlreadyExists | FailedPrecondition | OutOfRange
        | ResourceExhausted | Unauthenticated | PermissionDenied => Exit::Input,
        Cancelled | Unknown | DeadlineExceeded | Aborted | Unimplemented | Internal
        | Unavailable | DataLoss => Exit::Server,
    }
}

/// A failure on the server's side that is not a gRPC status (the in-process
/// server could not start, a stream ended early): exit status 2.
#[derive(Debug)]
pub struct ServerFault(pub String);

impl fmt::Display for ServerFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for ServerFault {}

/// Exit status of an error: the first gRPC status, transport error or
/// [`ServerFault`] in its chain decides; anything else (arguments, files,
/// parsing) is an input error.
pub fn of_error(e: &anyhow::Error) -> Exit {
    for cause in e.chain() {
        if let Some(s) = cause.downcast_ref::<tonic::Status>() {
            return of_status(s.code());
        }
        if cause.is::<tonic::transport::Error>() || cause.is::<ServerFault>() {
            return Exit::Server;
        }
    }
    Exit::Input
}

/// Exit status of a planned answer: [`Exit::Unverified`] when it failed its
/// own verification, unless `allow_failed`. Says why on stderr either way
/// (also with `--json`, whose stdout keeps the one result document).
pub fn of_verification(success: bool, reason: Option<&str>, allow_failed: bool) -> Exit {
    if success {
        return Exit::Success;
    }
    let why = reason.unwrap_or("no reason given");
    if allow_failed {
        eprintln!("warning: the plan failed its verification: {why} (exit 0: --allow-failed)");
        Exit::Success
    } else {
        eprintln!(
            "error: the plan failed its verification: {why} (exit 3; --allow-failed exits 0 and keeps the figures)"
        );
        Exit::Unverified
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    #[test]
    fn statuses_split_into_input_and_server() {
        assert_eq!(of_status(tonic::Code::InvalidArgument), Exit::Input);
        assert_eq!(of_status(tonic::Code::NotFound), Exit::Input);
        assert_eq!(of_status(tonic::Code::Unavailable), Exit::Server);
        assert_eq!(of_status(tonic::Code::Internal), Exit::Server);
        assert_eq!(
            [Exit::Success, Exit::Input, Exit::Server, Exit::Unverified].map(Exit::code),
            [0, 1, 2, 3]
        );
    }

    #[test]
    fn the_cause_decides_through_context() {
        let e = Err::<(), _>(tonic::Status::not_found("skills/x"))
            .context("reading")
            .unwrap_err();
        assert_eq!(of_error(&e), Exit::Input);
        let e = Err::<(), _>(ServerFault("stream ended".into()))
            .context("training")
            .unwrap_err();
        assert_eq!(of_error(&e), Exit::Server);
        assert_eq!(
            of_error(&anyhow::anyhow!("x.csv: cannot read")),
            Exit::Input
        );
    }

    #[test]
    fn a_failed_plan_exits_3_unless_allowed() {
        assert_eq!(of_verification(true, None, false), Exit::Success);
        assert_eq!(
            of_verification(false, Some("hit o1"), false),
            Exit::Unverified
        );
        assert_eq!(of_verification(false, Some("hit o1"), true), Exit::Success);
    }
}
