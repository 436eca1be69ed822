//! `phantom bag ...`: look inside MCAP bags.
use std::io::Write;

use anyhow::{Context, Result};
use clap::Subcommand;
use phantom_msgs::any;

/// Bag subcommands.
#[derive(Debug, Subcommand)]
pub enum BagCommand {
    /// Print each message of the supported types, like `ros2 topic echo` for a bag.
    Echo {
        /// The MCAP file.
        bag: std::path::PathBuf,
        /// Only this topic (repeatable).
        #[arg(long)]
        topic: Vec<String>,
        /// One JSON object per line: {"topic","log_time","type","msg"}.
        #[arg(long)]
        json: bool,
    },
}

/// Runs a bag subcommand.
pub fn run(cmd: BagCommand) -> Result<()> {
    match cmd {
        BagCommand::Echo { bag, topic, json } => echo(&bag, &topic, json),
    }
}

fn echo(path: &std::path::Path, topics: &[String], json: bool) -> Result<()> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let stream = mcap::MessageStream::new(&bytes)
        .with_context(|| format!("{} is not an MCAP file", path.display()))?;
    for message in stream {
        let message = message.with_context(|| format!("reading {}", path.display()))?;
        let topic = &message.channel.topic;
        if !topics.is_empty() && !topics.iter().any(|t| t == topic) {
            continue;
        }
        let Some(schema) = message.channel.schema.as_ref() else {
            continue;
        };
        if message.channel.message_encoding != "cdr" {
            continue;
        }
        let type_name = schema.name.as_str();
        let Some(msg) = any::decode_to_json(type_name, &message.data)
            .with_context(|| format!("{topic} at log_time {}", message.log_time))?
        else {
            continue;
        };
        let line = serde_json::json!({
            "topic": topic,
            "log_time": message.log_time,
            "type": type_name,
            "msg": msg,
        });
        if json {
            writeln!(out, "{line}")?;
        } else {
            writeln!(
                out,
                "{topic} @ {} ({type_name}):\n{:#}\n---",
                message.log_time, line["msg"]
            )?;
        }
    }
    out.flush()?;
    Ok(())
}
