//! How hugdrl's binaries (`hugdrl`, `can-bridge`, `ecu`) end on an error:
//! one line on stderr, the program's name first, and a failing exit code.

/// The error as one line, each cause after a colon, a cause whose text its
/// parent already shows left out (errors that print their source and also
/// return it from `source()` would otherwise say it twice); the backtrace
/// too under `RUST_BACKTRACE`.
#[must_use]
pub fn report(e: &anyhow::Error) -> String {
    let mut msg = e.to_string();
    for cause in e.chain().skip(1) {
        let text = cause.to_string();
        if !msg.contains(&text) {
            msg.push_str(": ");
            msg.push_str(&text);
        }
    }
    if std::env::var_os("RUST_BACKTRACE").is_some_and(|v| v != "0") {
        msg.push_str(&format!("\n{}", e.backtrace()));
    }
    msg
}

/// Runs a binary's body: success, or `PROG: the error` on stderr and exit
/// code 1.
pub fn run_main(prog: &str, run: impl FnOnce() -> anyhow::Result<()>) -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{prog}: {}", report(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_cause_its_parent_already_shows_is_said_once() {
        let inner = std::io::Error::other("disk full");
        let e = anyhow::Error::new(inner).context("writing x.log: disk full").context("recording");
        assert_eq!(super::report(&e).lines().next(), Some("recording: writing x.log: disk full"));
    }
}
