//! Isolated plugins: a stage run in a child process that exchanges Arrow IPC streams with the
//! host over its stdin and stdout, so that a plugin that segfaults, aborts or runs out of memory
//! ends the child with an error naming the plugin, not the whole `dfr` process.
//!
//! The child is the host's own executable started with a worker command (the CLI sets it with
//! [`set_worker`]); it loads the same library file, checks its SHA-256 against the host's, and
//! serves one call ([`serve`]). On its stdin comes one JSON line (the call: `fit` or `apply`,
//! the parameters and the fitted state) then the input as an Arrow IPC stream; on its stdout
//! goes the state bytes (`fit`) or the output as an Arrow IPC stream (`apply`). Its exit status
//! says how it ended. In-process stays the default: isolation costs a process start and a copy
//! of the data through a pipe each way.

use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::{Arc, OnceLock};
use std::thread::JoinHandle;

use arrow::array::{RecordBatch, RecordBatchReader};
use arrow::datatypes::SchemaRef;
use arrow::error::ArrowError;
use arrow::ipc::reader::StreamReader;
use arrow::ipc::writer::StreamWriter;
use dfr_plugin_sdk::BatchReader;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use super::{HostError, PluginLibrary};

/// How to start a worker: a program and the arguments before the worker's own.
#[derive(Debug, Clone)]
pub struct Worker {
    /// The executable (normally the running `dfr`).
    pub program: PathBuf,
    /// Arguments that select the worker command.
    pub args: Vec<String>,
}

static WORKER: OnceLock<Worker> = OnceLock::new();

/// Sets how isolated stages start their worker process (once, at start-up).
pub fn set_worker(worker: Worker) {
    let _ = WORKER.set(worker);
}

/// One call to a worker: the first line of its stdin.
#[derive(Debug, Serialize, Deserialize)]
pub struct WorkerCall {
    /// `fit` or `apply`.
    pub call: String,
    /// The library file.
    pub library: PathBuf,
    /// Its SHA-256 as the host loaded it (the worker refuses another file).
    pub sha256: String,
    /// The resolved parameters.
    pub params: Map<String, Value>,
    /// The fitted state, hex-encoded (empty for none).
    pub state: String,
}

/// A stage whose every call runs in a worker process.
#[derive(Debug)]
pub struct IsolatedStage {
    library: Arc<PluginLibrary>,
    params: Map<String, Value>,
    state: Vec<u8>,
}

/// How a worker ended, in words: its exit code, or the signal that killed it.
fn ended(status: std::process::ExitStatus) -> String {
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        if let Some(signal) = status.signal() {
            let name = match signal {
                4 => " (SIGILL)",
                6 => " (SIGABRT: the plugin aborted)",
                7 => " (SIGBUS)",
                9 => " (SIGKILL: killed, perhaps out of memory)",
                11 => " (SIGSEGV: the plugin read or wrote memory it does not own)",
                _ => "",
            };
            return format!("was killed by signal {signal}{name}");
        }
    }
    match status.code() {
        Some(code) => format!("exited with code {code}"),
        None => "ended".into(),
    }
}

impl IsolatedStage {
    /// A stage of `library` with these parameters, checked against its schema in the host (no
    /// plugin code runs in the host).
    pub fn new(
        library: Arc<PluginLibrary>,
        params: &Map<String, Value>,
    ) -> Result<Self, HostError> {
        let params = library
            .metadata()
            .resolve_params(params)
            .map_err(|message| HostError::Params { message })?;
        Ok(IsolatedStage { library, params, state: Vec::new() })
    }

    /// The plugin.
    pub fn library(&self) -> &Arc<PluginLibrary> {
        &self.library
    }

    /// The parameters it runs with (defaults filled in).
    pub fn params(&self) -> &Map<String, Value> {
        &self.params
    }

    /// Keeps a state to hand to the worker of every later call.
    pub fn load_state(&mut self, state: &[u8]) {
        self.state = state.to_vec();
    }

    fn crashed(&self, how: String, stderr: &str) -> HostError {
        let last = stderr.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("").trim();
        let said = if last.is_empty() { String::new() } else { format!(": {last}") };
        HostError::Isolated {
            plugin: self.library.metadata().name.clone(),
            path: self.library.path().to_path_buf(),
            message: format!("its isolated process {how}{said}"),
        }
    }

    /// Starts a worker for `call` and a thread feeding it `input`.
    fn start(
        &self,
        call: &str,
        input: BatchReader,
    ) -> Result<(Child, ChildStdout, JoinHandle<()>), HostError> {
        let worker = WORKER.get().ok_or_else(|| HostError::Isolated {
            plugin: self.library.metadata().name.clone(),
            path: self.library.path().to_path_buf(),
            message: "this program cannot start isolated plugins (no worker command)".into(),
        })?;
        let io = |e: std::io::Error| HostError::Isolated {
            plugin: self.library.metadata().name.clone(),
            path: self.library.path().to_path_buf(),
            message: format!(
                "cannot start its isolated process ({}): {e}",
                worker.program.display()
            ),
        };
        let mut child = Command::new(&worker.program)
            .args(&worker.args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(io)?;
        let header = WorkerCall {
            call: call.into(),
            library: self.library.path().to_path_buf(),
            sha256: self.library.sha256().to_string(),
            params: self.params.clone(),
            state: hex::encode(&self.state),
        };
        let (Some(mut stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else {
            let _ = child.kill();
            return Err(io(std::io::Error::other("no pipes to the child")));
        };
        // A worker that dies stops reading: the write then fails (SIGPIPE is ignored, as Rust
        // programs have it), the thread ends, and the exit status tells what happened.
        let feeder = std::thread::spawn(move || {
            let send = || -> Result<(), ArrowError> {
                let line = serde_json::to_string(&header)
                    .map_err(|e| ArrowError::ExternalError(Box::new(e)))?;
                writeln!(stdin, "{line}")?;
                let mut writer = StreamWriter::try_new(&mut stdin, &input.schema())?;
                for batch in input {
                    writer.write(&batch?)?;
                }
                writer.finish()
            };
            let _ = send();
        });
        Ok((child, stdout, feeder))
    }

    /// What a worker said on stderr (after it ended).
    fn stderr_of(child: &mut Child) -> String {
        let mut text = String::new();
        if let Some(mut e) = child.stderr.take() {
            let _ = e.read_to_string(&mut text);
        }
        text
    }

    /// Fits the stage in a worker; returns (and keeps) its state.
    pub fn fit(&mut self, input: BatchReader) -> Result<Vec<u8>, HostError> {
        let (mut child, mut stdout, feeder) = self.start("fit", input)?;
        let mut state = Vec::new();
        let read = stdout.read_to_end(&mut state);
        let _ = feeder.join();
        let stderr = Self::stderr_of(&mut child);
        let status =
            child.wait().map_err(|e| self.crashed(format!("could not be waited for: {e}"), ""))?;
        if !status.success() {
            return Err(self.crashed(ended(status), &stderr));
        }
        read.map_err(|e| self.crashed(format!("sent no state: {e}"), &stderr))?;
        self.state = state.clone();
        Ok(state)
    }

    /// Applies the stage in a worker; the output streams back as the worker writes it, and a
    /// worker that dies mid-stream ends the stream with an error naming the plugin.
    pub fn apply(&mut self, input: BatchReader) -> Result<BatchReader, HostError> {
        let (mut child, stdout, feeder) = self.start("apply", input)?;
        let reader = match StreamReader::try_new(BufReader::with_capacity(1 << 16, stdout), None) {
            Ok(r) => r,
            Err(e) => {
                let _ = feeder.join();
                let stderr = Self::stderr_of(&mut child);
                let how = match child.wait() {
                    Ok(status) if !status.success() => ended(status),
                    _ => format!("sent no output stream ({e})"),
                };
                return Err(self.crashed(how, &stderr));
            }
        };
        let schema = reader.schema();
        let kind = self.library.metadata().output;
        kind.check_schema(&schema).map_err(|message| HostError::WrongSchema {
            plugin: self.library.metadata().name.clone(),
            path: self.library.path().to_path_buf(),
            kind: kind.name().to_string(),
            message,
        })?;
        Ok(Box::new(IsolatedOutput {
            reader: Some(reader),
            schema,
            child,
            feeder: Some(feeder),
            stage: IsolatedStage {
                library: self.library.clone(),
                params: self.params.clone(),
                state: Vec::new(),
            },
        }))
    }
}

/// The output stream of a worker.
struct IsolatedOutput {
    reader: Option<StreamReader<BufReader<ChildStdout>>>,
    schema: SchemaRef,
    child: Child,
    feeder: Option<JoinHandle<()>>,
    stage: IsolatedStage,
}

impl IsolatedOutput {
    /// Waits for the worker once its stream has ended; an error unless it exited cleanly.
    fn finish(&mut self, cause: Option<ArrowError>) -> Option<Result<RecordBatch, ArrowError>> {
        self.reader = None;
        if let Some(f) = self.feeder.take() {
            let _ = f.join();
        }
        let stderr = IsolatedStage::stderr_of(&mut self.child);
        let failure = match self.child.wait() {
            Ok(status) if status.success() => match cause {
                None => return None,
                Some(e) => self.stage.crashed(format!("sent a broken stream ({e})"), &stderr),
            },
            Ok(status) => self.stage.crashed(ended(status), &stderr),
            Err(e) => self.stage.crashed(format!("could not be waited for: {e}"), &stderr),
        };
        Some(Err(ArrowError::ExternalError(Box::new(failure))))
    }
}

impl Iterator for IsolatedOutput {
    type Item = Result<RecordBatch, ArrowError>;

    fn next(&mut self) -> Option<Self::Item> {
        let next = self.reader.as_mut()?.next();
        match next {
            Some(Ok(batch)) if batch.schema().fields() != self.schema.fields() => {
                let e =
                    ArrowError::SchemaError("a batch's schema differs from its stream's".into());
                self.finish(Some(e))
            }
            Some(Ok(batch)) => Some(Ok(batch)),
            Some(Err(e)) => self.finish(Some(e)),
            None => self.finish(None),
        }
    }
}

impl RecordBatchReader for IsolatedOutput {
    fn schema(&self) -> SchemaRef {
        self.schema.clone()
    }
}

impl Drop for IsolatedOutput {
    fn drop(&mut self) {
        // Dropped before its end (the host stopped reading): stop the worker.
        if self.reader.is_some() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Serves one call in a worker process: reads the call and its input from `input`, runs the
/// plugin, writes the state or the output stream to `output`.
pub fn serve(input: impl Read + Send + 'static, mut output: impl Write) -> Result<(), HostError> {
    let mut input = BufReader::new(input);
    let mut line = String::new();
    let protocol = |message: String| HostError::Params { message };
    input.read_line(&mut line).map_err(|e| protocol(format!("reading the call: {e}")))?;
    let call: WorkerCall =
        serde_json::from_str(&line).map_err(|e| protocol(format!("a malformed call: {e}")))?;
    let library = PluginLibrary::load(Path::new(&call.library))?;
    if library.sha256() != call.sha256 {
        return Err(HostError::Unsafe {
            path: call.library.clone(),
            message: "the file changed since the host loaded it".into(),
        });
    }
    let mut stage = library.instantiate(&call.params)?;
    let state =
        hex::decode(&call.state).map_err(|e| protocol(format!("a malformed state: {e}")))?;
    if !state.is_empty() {
        stage.load_state(&state)?;
    }
    let arrow = |source| HostError::Arrow { plugin: library.metadata().name.clone(), source };
    let reader = StreamReader::try_new(input, None).map_err(arrow)?;
    let reader: BatchReader = Box::new(reader);
    let io = |e: std::io::Error| protocol(format!("writing to the host: {e}"));
    match call.call.as_str() {
        "fit" => {
            let state = stage.fit(reader)?;
            output.write_all(&state).map_err(io)?;
        }
        "apply" => {
            let out = stage.apply(reader)?;
            let mut writer = StreamWriter::try_new(&mut output, &out.schema()).map_err(arrow)?;
            for batch in out {
                writer.write(&batch.map_err(arrow)?).map_err(arrow)?;
            }
            writer.finish().map_err(arrow)?;
        }
        other => return Err(protocol(format!("unknown call '{other}'"))),
    }
    output.flush().map_err(io)
}
