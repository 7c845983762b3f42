//! Writing to stdout and stderr without panicking: `println!` and `eprintln!` panic when
//! the stream fails (`> /dev/full`, a closed pipe), which exits 101 with no useful message.
//! Every command writes through these functions instead, and a failed write is an error
//! like any other (exit 1).

use std::fmt;
use std::io::Write;

use anyhow::Context;

/// Writes `args` and a newline to stdout and flushes, so a full disk is reported here and
/// not lost at exit.
pub fn line(args: fmt::Arguments<'_>) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    writeln!(out, "{args}").and_then(|()| out.flush()).context("cannot write to stdout")
}

/// Writes `text` as it is to stdout and flushes.
pub fn text(text: &str) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes()).and_then(|()| out.flush()).context("cannot write to stdout")
}

/// Writes a progress message or warning and a newline to stderr.
pub fn note_line(args: fmt::Arguments<'_>) -> anyhow::Result<()> {
    let mut err = std::io::stderr().lock();
    writeln!(err, "{args}").and_then(|()| err.flush()).context("cannot write to stderr")
}

/// An error's message followed by each of its causes, `: `-separated (as `{:#}` prints an
/// `anyhow::Error`).
pub fn with_causes(error: &(dyn std::error::Error + 'static)) -> String {
    let mut text = error.to_string();
    let mut cause = error.source();
    while let Some(e) = cause {
        text.push_str(": ");
        text.push_str(&e.to_string());
        cause = e.source();
    }
    text
}

/// `println!` that returns an error instead of panicking.
macro_rules! outln {
    ($($arg:tt)*) => { $crate::output::line(format_args!($($arg)*)) };
}

/// `eprintln!` that returns an error instead of panicking.
macro_rules! note {
    ($($arg:tt)*) => { $crate::output::note_line(format_args!($($arg)*)) };
}

pub(crate) use {note, outln};
