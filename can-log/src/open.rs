//! One reader front for every supported format.

use crate::asc::AscReader;
use crate::blf::BlfReader;
use crate::candump::{Reader, Record};
use crate::{LogError, OnError, ParseError};
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::Path;

/// A log file's format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// can-utils `candump -L`.
    Candump,
    /// Vector ASC.
    Asc,
    /// Vector BLF.
    Blf,
}

impl Format {
    /// The format of a file: BLF by its signature (`LOGG`), else by its
    /// extension (`.asc`, `.blf`, `.log`), else by its first line (an ASC
    /// header starts `date`, `base` or `//`).
    #[must_use]
    pub fn detect(path: &Path, head: &[u8]) -> Self {
        if head.starts_with(&crate::blf::FILE_SIGNATURE) {
            return Self::Blf;
        }
        match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("asc") => Self::Asc,
            Some("blf") => Self::Blf,
            Some("log" | "candump") => Self::Candump,
            _ => {
                let first = head.split(|&b| b == b'\n').find(|l| !l.iter().all(u8::is_ascii_whitespace));
                let first = String::from_utf8_lossy(first.unwrap_or_default()).trim_start().to_ascii_lowercase();
                if ["date ", "base ", "//", "begin triggerblock"].iter().any(|p| first.starts_with(p)) {
                    Self::Asc
                } else {
                    Self::Candump
                }
            }
        }
    }

    /// Its name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Candump => "candump",
            Self::Asc => "Vector ASC",
            Self::Blf => "Vector BLF",
        }
    }

    /// What its readers count: lines, or BLF's objects.
    #[must_use]
    pub fn unit(self) -> &'static str {
        match self {
            Self::Candump | Self::Asc => "line",
            Self::Blf => "object",
        }
    }
}

/// Frames of a log of any supported format.
#[derive(Debug)]
pub enum AnyReader<R> {
    /// candump text.
    Candump(Reader<R>),
    /// Vector ASC.
    Asc(AscReader<R>),
    /// Vector BLF.
    Blf(BlfReader<R>),
}

/// Opens `path` in its [`Format`].
///
/// # Errors
/// The file cannot be opened or read.
pub fn open(path: &Path, on_error: OnError) -> std::io::Result<(Format, AnyReader<BufReader<File>>)> {
    let mut input = BufReader::with_capacity(1 << 16, File::open(path)?);
    let head = input.fill_buf()?.to_vec();
    let format = Format::detect(path, &head);
    Ok((format, AnyReader::new(format, input, on_error)))
}

impl<R: BufRead> AnyReader<R> {
    /// A reader of `format` over `input`.
    pub fn new(format: Format, input: R, on_error: OnError) -> Self {
        match format {
            Format::Candump => Self::Candump(Reader::new(input, on_error)),
            Format::Asc => Self::Asc(AscReader::new(input, on_error)),
            Format::Blf => Self::Blf(BlfReader::new(input, on_error)),
        }
    }

    /// The first skipped lines (or BLF objects), with their number and why.
    #[must_use]
    pub fn skipped(&self) -> Vec<(usize, String)> {
        let text = |k: &[(usize, ParseError)]| k.iter().map(|(l, e)| (*l, format!("line {l}: {e}"))).collect();
        match self {
            Self::Candump(r) => text(r.skipped()),
            Self::Asc(r) => text(r.skipped()),
            Self::Blf(r) => r.skipped().iter().map(|e| (e.object, e.to_string())).collect(),
        }
    }

    /// Lines skipped.
    #[must_use]
    pub fn skipped_count(&self) -> usize {
        match self {
            Self::Candump(r) => r.skipped_count(),
            Self::Asc(r) => r.skipped_count(),
            Self::Blf(r) => r.skipped_count(),
        }
    }

    /// Lines that are neither frames nor skipped (blank lines, ASC's other
    /// events and header, candump's drop notices; BLF's other objects).
    #[must_use]
    pub fn other_lines(&self) -> usize {
        match self {
            Self::Candump(r) => r.blank_lines() + r.drop_notices(),
            Self::Asc(r) => r.other_lines(),
            Self::Blf(r) => r.other_objects().values().sum::<u64>() as usize,
        }
    }

    /// Lines (BLF: objects) read.
    #[must_use]
    pub fn lines_read(&self) -> usize {
        match self {
            Self::Candump(r) => r.lines_read(),
            Self::Asc(r) => r.lines_read(),
            Self::Blf(r) => r.objects_read(),
        }
    }

    /// Frames the logger says it lost (candump's DROPCOUNT notices).
    #[must_use]
    pub fn dropped_frames(&self) -> u64 {
        match self {
            Self::Candump(r) => r.dropped_frames(),
            Self::Asc(_) | Self::Blf(_) => 0,
        }
    }

    /// The logger's drop notices.
    #[must_use]
    pub fn drop_notices(&self) -> usize {
        match self {
            Self::Candump(r) => r.drop_notices(),
            Self::Asc(_) | Self::Blf(_) => 0,
        }
    }
}

impl<R: BufRead> Iterator for AnyReader<R> {
    type Item = Result<(usize, Record), LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        match self {
            Self::Candump(r) => r.next(),
            Self::Asc(r) => r.next(),
            Self::Blf(r) => r.next(),
        }
    }
}
