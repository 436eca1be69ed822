//! How the binaries print an error: its cause chain, each cause once.
//!
//! Many errors (ours and our dependencies') put their cause's text in their own message *and*
//! return the cause from `source()`, so printing the chain verbatim says the same thing twice
//! ("…: No such file or directory (os error 2): No such file or directory (os error 2)"). The
//! chain is printed outermost first; a cause whose text the message so far already contains
//! adds nothing and is left out.

/// The error and its causes, joined by ": ", without repeats.
pub fn error_chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let part = c.to_string();
        if !part.is_empty() && !text.contains(&part) {
            text.push_str(": ");
            text.push_str(&part);
        }
        cause = c.source();
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("{path}: {source}")]
    struct Repeats {
        path: String,
        source: std::io::Error,
    }

    #[derive(Debug, thiserror::Error)]
    #[error("opening the bag")]
    struct Opening(#[source] Repeats);

    #[test]
    fn a_cause_already_in_the_message_is_said_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file (os error 2)");
        let e = Opening(Repeats {
            path: "missing.mcap".into(),
            source: io,
        });
        assert_eq!(
            error_chain(&e),
            "opening the bag: missing.mcap: No such file (os error 2)"
        );
    }
}
