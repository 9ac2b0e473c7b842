//! Computing a descriptor in a child process (`tdsearch __compute-job`), so that a crash of the
//! numerical code (an abort, a stack overflow, a kill by the OOM killer) ends the child, not the
//! worker, and is attributed to the job that caused it. A worker killed from outside is then
//! told apart from a job that kills its workers: only the second counts towards
//! `max_attempts`.
//!
//! Protocol: the parent runs `EXE __compute-job DESCRIPTOR_ID --max-bytes B --max-vertices V
//! --max-faces F`, writes the canonical mesh bytes to its stdin and closes it; the child writes
//! one answer to stdout and exits 0:
//! - `0u8, compute_ms: f64 LE, n: u32 LE, n x f32 LE, m: u32 LE (u32::MAX = no field), m x f32 LE`
//! - `1u8, UTF-8 reason`: the descriptor cannot be computed (a normal failure, not a crash).
//!
//! Anything else (a signal, another exit status, a short answer) is a crash.

use std::io::{Read, Write};
use std::path::Path;
use std::process::{Command, Stdio};

use tdsearch_descriptor::DescriptorSpec;
use tdsearch_mesh::Limits;
use tdsearch_queue::JobFailure;
use tdsearch_store::StoredDescriptor;

use crate::engine::compute_job;

/// The hidden subcommand of the `tdsearch` binary that runs [`child_main`].
pub const CHILD_SUBCOMMAND: &str = "__compute-job";

/// Why a computation in a child gave no descriptor.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ChildFailure {
    /// The descriptor cannot be computed (the child said why): fail the job.
    Failed(String),
    /// The child died (how): count a crash against the job.
    Crashed(String),
}

/// The arguments after [`CHILD_SUBCOMMAND`].
pub fn child_args(descriptor_id: &str, limits: &Limits) -> Vec<String> {
    vec![
        descriptor_id.to_string(),
        "--max-bytes".into(),
        limits.max_bytes.to_string(),
        "--max-vertices".into(),
        limits.max_vertices.to_string(),
        "--max-faces".into(),
        limits.max_faces.to_string(),
    ]
}

/// Computes `descriptor_id` of the canonical mesh `bytes` in a child process of `exe`.
/// `abort` makes the child abort at once (the fault tests' poison hook).
///
/// # Errors
/// [`ChildFailure`]: the child's reason, or how it died.
pub fn compute_in_child(
    exe: &Path,
    bytes: &[u8],
    descriptor_id: &str,
    limits: &Limits,
    abort: bool,
) -> Result<StoredDescriptor, ChildFailure> {
    let crashed = |why: String| ChildFailure::Crashed(why);
    let mut cmd = Command::new(exe);
    cmd.arg(CHILD_SUBCOMMAND).args(child_args(descriptor_id, limits));
    if abort {
        cmd.arg("--abort");
    }
    let mut child = cmd
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|e| crashed(format!("cannot start {}: {e}", exe.display())))?;
    let mut stdin = child.stdin.take().expect("piped stdin");
    let mut stdout = child.stdout.take().expect("piped stdout");
    let answer = std::thread::scope(|s| {
        // Writing and reading at once: a child that stops reading cannot block the parent.
        s.spawn(move || {
            let _ = stdin.write_all(bytes);
        });
        let mut out = Vec::new();
        let read = stdout.read_to_end(&mut out);
        read.map(|_| out)
    });
    let status = child.wait().map_err(|e| crashed(format!("waiting for the child: {e}")))?;
    let out = answer.map_err(|e| crashed(format!("reading the child's answer: {e}")))?;
    if !status.success() {
        return Err(crashed(describe_exit(status)));
    }
    decode_answer(&out).ok_or_else(|| crashed("the child's answer is cut short".into()))?
}

/// Computes `descriptor_id` of a stored (canonical) mesh with its seconds: in a child process
/// of `exe` when given (a child that dies is [`JobFailure::Crashed`]), else on this thread.
/// `abort` is the fault tests' poison hook: the child aborts; without a child it is ignored
/// (this process is not to be crashed).
pub(crate) fn compute_stored(
    exe: Option<&Path>,
    bytes: &[u8],
    descriptor_id: &str,
    default: &DescriptorSpec,
    limits: &Limits,
    abort: bool,
) -> Result<(StoredDescriptor, f64), JobFailure> {
    let Some(exe) = exe else {
        return compute_job(bytes, descriptor_id, default, limits).map_err(JobFailure::Failed);
    };
    match compute_in_child(exe, bytes, descriptor_id, limits, abort) {
        Ok(d) => {
            let secs = d.compute_ms / 1e3;
            metrics::histogram!("tdsearch_descriptor_seconds").record(secs);
            Ok((d, secs))
        }
        Err(ChildFailure::Failed(reason)) => Err(JobFailure::Failed(reason)),
        Err(ChildFailure::Crashed(how)) => {
            tracing::warn!(%how, "a descriptor computation crashed");
            metrics::counter!("tdsearch_jobs_crashed_total").increment(1);
            Err(JobFailure::Crashed(how))
        }
    }
}

/// Test hook (the fault tests): a worker with this variable set makes the compute process of
/// the job of a shape with that name abort, as a crash in the numerical code would. Read only
/// when computations run in child processes.
pub(crate) const ABORT_ON_NAME_ENV: &str = "TDSEARCH_TEST_ABORT_ON_NAME";

/// Test hook (the fault tests): a compute process started with this variable set to a number
/// of milliseconds waits that long before it computes, so a test can kill the service while a
/// job is certainly running however fast the machine is.
pub(crate) const COMPUTE_DELAY_ENV: &str = "TDSEARCH_TEST_COMPUTE_DELAY_MS";

/// Whether the test hook names `name`.
pub(crate) fn abort_hook(name: Option<&str>) -> bool {
    static HOOK: std::sync::OnceLock<Option<String>> = std::sync::OnceLock::new();
    let hook = HOOK.get_or_init(|| std::env::var(ABORT_ON_NAME_ENV).ok().filter(|n| !n.is_empty()));
    hook.is_some() && hook.as_deref() == name
}

fn describe_exit(status: std::process::ExitStatus) -> String {
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        if let Some(sig) = status.signal() {
            let name = match sig {
                6 => " (SIGABRT)",
                9 => " (SIGKILL: out of memory?)",
                11 => " (SIGSEGV)",
                _ => "",
            };
            return format!("killed by signal {sig}{name}");
        }
    }
    format!("exited with {status}")
}

/// The child's side: reads the mesh from stdin, computes, writes the answer to stdout.
/// Returns the process exit status (0 whenever an answer was written).
pub fn child_main(descriptor_id: &str, limits: Limits, abort: bool) -> i32 {
    if abort {
        std::process::abort();
    }
    exit_with_parent();
    if let Some(ms) = std::env::var(COMPUTE_DELAY_ENV).ok().and_then(|v| v.parse::<u64>().ok()) {
        std::thread::sleep(std::time::Duration::from_millis(ms.min(60_000)));
    }
    let mut bytes = Vec::new();
    if std::io::stdin().read_to_end(&mut bytes).is_err() {
        return 2;
    }
    let default = DescriptorSpec::default();
    let answer = encode_answer(&compute_job(&bytes, descriptor_id, &default, &limits).map(|r| r.0));
    let mut out = std::io::stdout().lock();
    if out.write_all(&answer).and_then(|()| out.flush()).is_err() {
        return 2;
    }
    0
}

/// Ends this process when its parent (the worker) goes away, so a worker killed mid-job does
/// not leave its computation running: the answer would have nowhere to go.
fn exit_with_parent() {
    #[cfg(unix)]
    {
        let parent = std::os::unix::process::parent_id();
        std::thread::spawn(move || loop {
            std::thread::sleep(std::time::Duration::from_millis(100));
            if std::os::unix::process::parent_id() != parent {
                std::process::exit(3);
            }
        });
    }
}

fn encode_answer(r: &Result<StoredDescriptor, String>) -> Vec<u8> {
    match r {
        Err(reason) => {
            let mut out = vec![1u8];
            out.extend_from_slice(reason.as_bytes());
            out
        }
        Ok(d) => {
            let field = d.field.as_deref();
            let n = d.values.len() + field.map_or(0, <[f32]>::len);
            let mut out = Vec::with_capacity(17 + 4 * n);
            out.push(0u8);
            out.extend_from_slice(&d.compute_ms.to_le_bytes());
            out.extend_from_slice(&(d.values.len() as u32).to_le_bytes());
            for x in &d.values {
                out.extend_from_slice(&x.to_le_bytes());
            }
            let m = field.map_or(u32::MAX, |f| f.len() as u32);
            out.extend_from_slice(&m.to_le_bytes());
            for x in field.unwrap_or(&[]) {
                out.extend_from_slice(&x.to_le_bytes());
            }
            out
        }
    }
}

/// `None` when the answer is cut short or malformed.
fn decode_answer(b: &[u8]) -> Option<Result<StoredDescriptor, ChildFailure>> {
    let (&tag, rest) = b.split_first()?;
    if tag == 1 {
        return Some(Err(ChildFailure::Failed(String::from_utf8_lossy(rest).into_owned())));
    }
    if tag != 0 {
        return None;
    }
    let mut at = 0usize;
    let mut take = |n: usize| -> Option<&[u8]> {
        let s = rest.get(at..at.checked_add(n)?)?;
        at += n;
        Some(s)
    };
    let compute_ms = f64::from_le_bytes(take(8)?.try_into().ok()?);
    let floats = |b: &[u8]| -> Vec<f32> {
        b.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect()
    };
    let n = u32::from_le_bytes(take(4)?.try_into().ok()?) as usize;
    let values = floats(take(n.checked_mul(4)?)?);
    let m = u32::from_le_bytes(take(4)?.try_into().ok()?);
    let field =
        if m == u32::MAX { None } else { Some(floats(take((m as usize).checked_mul(4)?)?)) };
    if at != rest.len() {
        return None;
    }
    Some(Ok(StoredDescriptor { values, field, compute_ms }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_round_trip_and_short_ones_are_refused() {
        let d = StoredDescriptor {
            values: vec![0.5, -1.25e-30, f32::MAX],
            field: Some(vec![1.0, 2.0]),
            compute_ms: 3.5,
        };
        for r in [Ok(d.clone()), Ok(StoredDescriptor { field: None, ..d }), Err("no".to_string())] {
            let b = encode_answer(&r);
            let back = decode_answer(&b).expect("decodes");
            assert_eq!(back, r.map_err(ChildFailure::Failed));
            if b[0] == 0 {
                assert!(decode_answer(&b[..b.len() - 1]).is_none(), "cut short");
            }
        }
        assert!(decode_answer(&[]).is_none());
        assert!(decode_answer(&[7]).is_none());
    }
}
