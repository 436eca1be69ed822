//! `phantom bag ...`: look inside MCAP bags, and cut them.
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Subcommand;
use phantom_bag::{BagReader, BagSummary, BagWriter, Filter, RawTopic, ReadMode, WriterSettings};

/// Bag subcommands.
#[derive(Debug, Subcommand)]
pub enum BagCommand {
    /// Topics, types, counts and time span, like `ros2 bag info`. A bag without a summary (its
    /// recorder was killed) is scanned, and what could be recovered is reported.
    Info {
        /// The MCAP file.
        bag: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
        /// Scan every chunk (checking CRCs) even when the summary is intact.
        #[arg(long)]
        verify: bool,
    },
    /// Print each message of the supported types, like `ros2 topic echo` for a bag.
    Echo {
        /// The MCAP file.
        bag: PathBuf,
        /// Only this topic (repeatable).
        #[arg(long)]
        topic: Vec<String>,
        /// One JSON object per line: {"topic","log_time","type","msg"}.
        #[arg(long)]
        json: bool,
        /// Read a damaged or unfinished bag as far as it goes instead of failing at the damage.
        #[arg(long)]
        tolerant: bool,
    },
    /// Copy the messages of some topics and a time range into a new bag (any type, raw CDR
    /// with its schema, so nothing is lost).
    Filter {
        /// Input MCAP file.
        input: PathBuf,
        /// Output MCAP file.
        output: PathBuf,
        /// Keep only this topic (repeatable; default all).
        #[arg(long)]
        topic: Vec<String>,
        /// Keep messages with log_time >= this, ns since the epoch.
        #[arg(long)]
        start: Option<u64>,
        /// Keep messages with log_time <= this, ns since the epoch.
        #[arg(long)]
        end: Option<u64>,
        /// Copy what can be recovered from a damaged input.
        #[arg(long)]
        tolerant: bool,
    },
}

/// Runs a bag subcommand.
pub fn run(cmd: BagCommand) -> Result<()> {
    match cmd {
        BagCommand::Info { bag, json, verify } => info(&bag, json, verify),
        BagCommand::Echo {
            bag,
            topic,
            json,
            tolerant,
        } => echo(&bag, topic, json, tolerant),
        BagCommand::Filter {
            input,
            output,
            topic,
            start,
            end,
            tolerant,
        } => filter(
            &input,
            &output,
            Filter {
                topics: topic,
                start_ns: start,
                end_ns: end,
            },
            tolerant,
        ),
    }
}

fn mode(tolerant: bool) -> ReadMode {
    if tolerant {
        ReadMode::Tolerant
    } else {
        ReadMode::Strict
    }
}

fn info(path: &Path, json: bool, verify: bool) -> Result<()> {
    let reader = BagReader::open(path)?;
    let summary = BagSummary::of(&reader, verify)?;
    if json {
        println!("{}", summary.to_json());
    } else {
        print!("{summary}");
    }
    Ok(())
}

fn echo(path: &Path, topics: Vec<String>, json: bool, tolerant: bool) -> Result<()> {
    let reader = BagReader::open(path)?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let mut messages = reader.messages_with(Filter::topics(topics), mode(tolerant))?;
    for message in messages.by_ref() {
        let message = message?;
        let Some(msg) = message.to_json()? else {
            continue;
        };
        let line = serde_json::json!({
            "topic": message.topic(),
            "log_time": message.log_time,
            "type": message.type_name(),
            "msg": msg,
        });
        if json {
            writeln!(out, "{line}")?;
        } else {
            writeln!(
                out,
                "{} @ {} ({}):\n{:#}\n---",
                message.topic(),
                message.log_time,
                message.type_name(),
                line["msg"]
            )?;
        }
    }
    out.flush()?;
    report_recovery(messages.report());
    Ok(())
}

fn report_recovery(r: &phantom_bag::ReadReport) {
    for d in &r.skipped_chunks {
        eprintln!(
            "phantom: skipped damaged chunk at byte {}: {}",
            d.offset, d.reason
        );
    }
    for d in &r.damaged_indexes {
        eprintln!(
            "phantom: damaged message index at byte {} (messages intact): {}",
            d.offset, d.reason
        );
    }
    if let Some(d) = &r.stopped {
        eprintln!(
            "phantom: recovered {} messages ({} of {} bytes); stopped at byte {}: {}",
            r.messages, r.good_bytes, r.file_bytes, d.offset, d.reason
        );
    }
}

fn filter(input: &Path, output: &Path, f: Filter, tolerant: bool) -> Result<()> {
    if input == output {
        bail!("input and output are the same file");
    }
    let reader = BagReader::open(input)?;
    let mut writer = BagWriter::create(output, WriterSettings::default())?;
    let mut messages = reader.messages_with(f, mode(tolerant))?;
    for message in messages.by_ref() {
        let m = message?;
        let id = match writer.topic_id(m.topic()) {
            Some(id) => id,
            None => {
                let c = &m.channel;
                writer.add_raw_topic(RawTopic::copy_of(c))?
            }
        };
        writer.write_raw(id, m.data(), m.log_time, m.publish_time)?;
    }
    report_recovery(messages.report());
    let report = writer
        .finish()
        .with_context(|| format!("finishing {}", output.display()))?;
    eprintln!(
        "phantom: wrote {} messages to {}",
        report.message_count,
        output.display()
    );
    Ok(())
}
