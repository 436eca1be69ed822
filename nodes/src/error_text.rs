//! How the binaries print an error: its cause chain, each cause once
//! ([`phantom_core::error_text`]).
pub use phantom_core::error_text::error_chain;

/// [`error_chain`] of an `anyhow::Error` (its context layers and the error inside).
pub fn anyhow_chain(e: &anyhow::Error) -> String {
    error_chain(e.as_ref())
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context as _;

    #[test]
    fn context_layers_that_repeat_their_cause_say_it_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file (os error 2)");
        let e = Err::<(), _>(io)
            .context("missing.mcap: No such file (os error 2)")
            .context("opening the bag")
            .expect_err("error");
        assert_eq!(
            anyhow_chain(&e),
            "opening the bag: missing.mcap: No such file (os error 2)"
        );
        assert_eq!(format!("{e:#}").matches("No such file").count(), 2);
    }
}
