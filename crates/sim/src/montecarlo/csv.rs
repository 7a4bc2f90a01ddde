//! Samples files: one CSV row per sample in index order, streamed chunk by
//! chunk, resumable after any interruption, shardable, mergeable.

use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::SweepError;
use super::case::CaseFactory;
use super::engine::MonteCarlo;
use super::row::{Row, parse_line};
use super::summary::{Summary, SummaryBuilder};

/// How [`MonteCarlo::to_csv`] writes its file.
#[derive(Debug, Clone, Default)]
pub struct CsvOptions {
    /// Shard `K` of `N` (1-based): the contiguous index range
    /// [`super::Space::shard_range`]; `None`: the whole sweep.
    pub shard: Option<(u64, u64)>,
    /// Complete an interrupted file instead of refusing to touch it.
    pub resume: bool,
    /// Overwrite an existing file.
    pub force: bool,
    /// A file written beside the samples with text that identifies the sweep
    /// (the CLI's resolved scenario, which makes every row replayable). On
    /// resume it must exist and match, so rows of two sweeps never mix.
    pub sidecar: Option<(PathBuf, String)>,
}

/// FNV-1a, 64 bit: a stable hash of a sweep's identifying text.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ *b as u64).wrapping_mul(0x0000_0100_0000_01b3))
}

/// Checks an existing partial output: the header, rows contiguous from
/// `range.start` and well formed; a torn last line (no newline) is dropped.
/// Returns the next index and the byte length of the valid prefix.
fn scan_existing<F: CaseFactory>(
    mc: &MonteCarlo<F>,
    path: &Path,
    header: &str,
    range: &std::ops::Range<u64>,
) -> Result<(u64, u64), SweepError> {
    let f = File::open(path).map_err(|e| SweepError::io(path, e))?;
    let mut r = BufReader::new(f);
    let mut line = String::new();
    let (mut valid, mut next, mut lineno) = (0u64, range.start, 0u64);
    loop {
        line.clear();
        let k = r.read_line(&mut line).map_err(|e| SweepError::io(path, e))?;
        if k == 0 {
            break;
        }
        lineno += 1;
        if !line.ends_with('\n') {
            break; // torn write from an interruption: rewritten
        }
        let body = line.trim_end_matches('\n');
        if lineno == 1 {
            if body != header {
                return Err(SweepError::file(path, "--resume: the header differs: it is not an output of this sweep; nothing was changed"));
            }
        } else {
            match mc.parse_line(body) {
                Some(row) if row.index == next => next += 1,
                _ => {
                    return Err(SweepError::file(
                        path,
                        format!("--resume: line {lineno} is corrupt (expected sample {next}); nothing was changed"),
                    ));
                }
            }
        }
        valid += k as u64;
    }
    if valid == 0 {
        return Err(SweepError::file(path, "--resume: the file is empty or has no complete header; nothing was changed"));
    }
    if next > range.end {
        return Err(SweepError::file(path, "--resume: the file has more rows than this shard; nothing was changed"));
    }
    Ok((next, valid))
}

impl<F: CaseFactory> MonteCarlo<F> {
    /// Streams the rows (of a shard, if asked) to `path`, flushing every
    /// chunk: an interrupted run (even `kill -9`) loses no finished chunk,
    /// and the same call with `resume` completes the file to exactly what an
    /// uninterrupted run writes. Returns the summary of the file's rows.
    pub fn to_csv(&self, path: &Path, opts: &CsvOptions) -> Result<Summary, SweepError> {
        let range = match opts.shard {
            Some((k, n)) => self.space().shard_range(k, n)?,
            None => 0..self.space().n,
        };
        let header = self.header();
        let (start, mut writer) = if opts.resume && path.exists() {
            if let Some((side, text)) = &opts.sidecar {
                let prev = std::fs::read_to_string(side).map_err(|_| {
                    SweepError::file(path, format!("--resume: `{}` (what identifies the sweep) is missing, so the rows cannot be checked against this sweep; nothing was changed", side.display()))
                })?;
                if fnv1a(prev.as_bytes()) != fnv1a(text.as_bytes()) {
                    return Err(SweepError::file(
                        path,
                        format!(
                            "--resume: the sweep differs from the one the file was made with (`{}`); nothing was changed",
                            side.display()
                        ),
                    ));
                }
            }
            let (next, valid) = scan_existing(self, path, &header, &range)?;
            let mut f = OpenOptions::new().write(true).open(path).map_err(|e| SweepError::io(path, e))?;
            f.set_len(valid).map_err(|e| SweepError::io(path, e))?;
            f.seek(SeekFrom::End(0)).map_err(|e| SweepError::io(path, e))?;
            (next, BufWriter::new(f))
        } else {
            let exists = std::fs::metadata(path).map(|m| m.len() > 0).unwrap_or(false);
            if exists && !opts.force {
                return Err(SweepError::file(path, "exists: pass --resume to complete it, or --force to overwrite it"));
            }
            let mut f = BufWriter::new(File::create(path).map_err(|e| SweepError::io(path, e))?);
            writeln!(f, "{header}").and_then(|_| f.flush()).map_err(|e| SweepError::io(path, e))?;
            (range.start, f)
        };
        if let Some((side, text)) = &opts.sidecar {
            std::fs::write(side, text).map_err(|e| SweepError::io(side, e))?;
        }
        let t0 = Instant::now();
        let chunk = self.chunk_size();
        let mut written = 0u64;
        self.for_each(start..range.end, |row| -> Result<(), SweepError> {
            writeln!(writer, "{}", self.line(&row)).map_err(|e| SweepError::io(path, e))?;
            written += 1;
            if written.is_multiple_of(chunk) {
                // each finished chunk reaches the disk: an interrupted sweep loses no finished work
                writer.flush().map_err(|e| SweepError::io(path, e))?;
            }
            Ok(())
        })?;
        writer.flush().map_err(|e| SweepError::io(path, e))?;
        drop(writer);
        let wall = t0.elapsed().as_secs_f64();
        let mut s = summarize_file(path)?;
        s.timing(written, wall, self.n_threads());
        Ok(s)
    }
}

/// The columns of a samples file: (varied names, certified set names).
fn layout(path: &Path, header: &str) -> Result<(Vec<String>, Vec<String>), SweepError> {
    let cols: Vec<&str> = header.trim_end().split(',').collect();
    let io = cols.iter().position(|c| *c == "outcome").filter(|&i| i >= 1 && cols[0] == "index" && cols.len() >= i + 6);
    let io =
        io.ok_or_else(|| SweepError::file(path, "not a samples file (its header lacks index, ..., outcome, t_final, ..., rhs_evals)"))?;
    let sets: Vec<String> = cols[io + 6..].iter().map(|c| c.trim_start_matches("in_").to_string()).collect();
    Ok((cols[1..io].iter().map(|s| s.to_string()).collect(), sets))
}

/// The rows of a samples file, read and checked one by one (a torn or
/// corrupt line is an error naming it).
pub struct RowReader {
    path: PathBuf,
    r: BufReader<File>,
    lineno: u64,
    /// The varied coordinates' names (the columns between `index` and `outcome`).
    pub axes: Vec<String>,
    /// The certified sets' names (the `in_<set>` columns).
    pub sets: Vec<String>,
}

impl RowReader {
    pub fn open(path: &Path) -> Result<Self, SweepError> {
        let f = File::open(path).map_err(|e| SweepError::io(path, e))?;
        let mut r = BufReader::new(f);
        let mut header = String::new();
        r.read_line(&mut header).map_err(|e| SweepError::io(path, e))?;
        let (axes, sets) = layout(path, &header)?;
        Ok(RowReader { path: path.to_path_buf(), r, lineno: 1, axes, sets })
    }
}

impl Iterator for RowReader {
    type Item = Result<Row, SweepError>;
    fn next(&mut self) -> Option<Self::Item> {
        let mut line = String::new();
        match self.r.read_line(&mut line) {
            Err(e) => return Some(Err(SweepError::io(&self.path, e))),
            Ok(0) => return None,
            Ok(_) => {}
        }
        self.lineno += 1;
        if !line.ends_with('\n') {
            return Some(Err(SweepError::file(
                &self.path,
                format!("line {} is truncated (an interrupted write: finish it with --resume)", self.lineno),
            )));
        }
        Some(
            parse_line(line.trim_end_matches('\n'), self.axes.len(), self.sets.len())
                .ok_or_else(|| SweepError::file(&self.path, format!("line {} is corrupt", self.lineno))),
        )
    }
}

/// The rows of a samples file with its axis names and certified set names.
pub type SamplesFile = (Vec<String>, Vec<String>, Vec<Row>);

/// Every row of a samples file, with its axes and set names.
pub fn read_rows(path: &Path) -> Result<SamplesFile, SweepError> {
    let reader = RowReader::open(path)?;
    let (axes, sets) = (reader.axes.clone(), reader.sets.clone());
    let rows = reader.collect::<Result<Vec<_>, _>>()?;
    Ok((axes, sets, rows))
}

/// The summary of a samples file's rows (streamed: constant memory).
pub fn summarize_file(path: &Path) -> Result<Summary, SweepError> {
    let reader = RowReader::open(path)?;
    let mut b = SummaryBuilder::new(&reader.sets);
    for r in reader {
        b.add(&r?);
    }
    Ok(b.finish())
}

/// Joins shard files of one sweep into the single-run file, written
/// atomically (a temporary file renamed): the headers and the sidecars (what
/// identifies the sweep, if present) must agree, every row must be whole,
/// and the indices must be contiguous from 0 with none repeated; otherwise
/// nothing is written. Returns the number of rows. A missing last shard
/// cannot be seen from the rows alone: [`merge_expecting`] also checks the
/// total.
pub fn merge(inputs: &[PathBuf], out: &Path, sidecar_of: impl Fn(&Path) -> PathBuf, force: bool) -> Result<u64, SweepError> {
    merge_expecting(inputs, out, sidecar_of, force, None)
}

/// [`merge`], checking also that the shards hold exactly `expected_rows` rows
/// (the sweep's `n`): a left-out last shard is refused, not silently merged
/// into a shorter file.
pub fn merge_expecting(
    inputs: &[PathBuf],
    out: &Path,
    sidecar_of: impl Fn(&Path) -> PathBuf,
    force: bool,
    expected_rows: Option<u64>,
) -> Result<u64, SweepError> {
    if inputs.is_empty() {
        return Err(SweepError::Invalid("merge: give at least one shard file".into()));
    }
    if let Some(p) = inputs.iter().find(|p| same_file(p, out)) {
        return Err(SweepError::file(out, format!("merge: the output is also an input (`{}`)", p.display())));
    }
    if out.exists() && !force {
        return Err(SweepError::file(out, "exists: pass --force to overwrite it"));
    }
    let side0 = std::fs::read(sidecar_of(&inputs[0])).ok();
    let mut files = Vec::new();
    let mut header: Option<String> = None;
    for p in inputs {
        let side = std::fs::read(sidecar_of(p)).ok();
        if side != side0 {
            return Err(SweepError::file(
                p,
                format!("merge: made by a different sweep than `{}` (their scenarios differ)", inputs[0].display()),
            ));
        }
        let mut r = BufReader::new(File::open(p).map_err(|e| SweepError::io(p, e))?);
        let mut h = String::new();
        r.read_line(&mut h).map_err(|e| SweepError::io(p, e))?;
        if !h.ends_with('\n') {
            return Err(SweepError::file(p, "merge: not a samples file (no header)"));
        }
        layout(p, &h)?;
        match &header {
            None => header = Some(h.clone()),
            Some(h0) if *h0 != h => return Err(SweepError::file(p, format!("merge: the header differs from `{}`", inputs[0].display()))),
            _ => {}
        }
        files.push((p.clone(), r));
    }
    let header = header.unwrap_or_default();
    let n_fields = header.trim_end().split(',').count();
    let next_of = |p: &Path, r: &mut BufReader<File>| -> Result<Option<(u64, String)>, SweepError> {
        let mut line = String::new();
        if r.read_line(&mut line).map_err(|e| SweepError::io(p, e))? == 0 {
            return Ok(None);
        }
        if !line.ends_with('\n') {
            return Err(SweepError::file(p, "merge: the last row is truncated (an interrupted shard: finish it with --resume)"));
        }
        let body = line.trim_end_matches('\n').to_string();
        let f: Vec<&str> = body.split(',').collect();
        match f[0].parse::<u64>().ok().filter(|_| f.len() == n_fields) {
            Some(i) => Ok(Some((i, body))),
            None => Err(SweepError::file(p, format!("merge: corrupt row `{}`", body.chars().take(60).collect::<String>()))),
        }
    };
    let mut heads = Vec::new();
    for (p, r) in files.iter_mut() {
        heads.push(next_of(p, r)?);
    }
    let tmp = {
        let mut s = out.as_os_str().to_owned();
        s.push(".partial");
        PathBuf::from(s)
    };
    let result = (|| -> Result<u64, SweepError> {
        let mut w = BufWriter::new(File::create(&tmp).map_err(|e| SweepError::io(&tmp, e))?);
        w.write_all(header.as_bytes()).map_err(|e| SweepError::io(&tmp, e))?;
        let mut count = 0u64;
        loop {
            let best = heads.iter().enumerate().filter_map(|(k, h)| h.as_ref().map(|(i, _)| (*i, k))).min();
            let Some((i, k)) = best else { break };
            if i != count {
                let p = files[k].0.display();
                return Err(if i < count {
                    SweepError::Invalid(format!("merge: sample {i} appears twice (again in `{p}`)"))
                } else {
                    SweepError::Invalid(format!("merge: samples {count}..{i} are missing (a shard was left out?); next is in `{p}`"))
                });
            }
            let (_, line) = heads[k].take().expect("best is Some");
            writeln!(w, "{line}").map_err(|e| SweepError::io(&tmp, e))?;
            count += 1;
            let (p, r) = &mut files[k];
            heads[k] = next_of(p, r)?;
        }
        if let Some(n) = expected_rows.filter(|&n| n != count) {
            return Err(SweepError::Invalid(if count < n {
                format!(
                    "merge: the shards hold samples 0..{count} of {n}: samples {count}..{n} are missing (the last shard was left out or is unfinished: finish it with --resume)"
                )
            } else {
                format!("merge: the shards hold {count} samples, more than the sweep's {n}")
            }));
        }
        w.flush().map_err(|e| SweepError::io(&tmp, e))?;
        Ok(count)
    })();
    match result {
        Ok(count) => {
            std::fs::rename(&tmp, out).map_err(|e| SweepError::io(out, e))?;
            if let Some(s) = side0 {
                let so = sidecar_of(out);
                std::fs::write(&so, s).map_err(|e| SweepError::io(&so, e))?;
            }
            Ok(count)
        }
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

/// Whether two paths name the same file (canonical paths; a missing file is never the same).
pub fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}
