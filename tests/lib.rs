//! Shared helpers for the end-to-end tests: mesh writers for every upload format, an
//! in-process server on port 0 over a real sled directory, a child-process server (the real
//! `tdsearch` binary) that can be killed with SIGKILL, and small HTTP helpers.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use tdsearch_mesh::TriMesh;
use tdsearch_server::{Application, Config, ShutdownHandle};

pub use tdsearch_mesh::primitives;

/// A copy of `mesh` whose coordinates are exactly representable as `f32`, so that text and
/// binary formats describe identical geometry.
pub fn f32_exact(mesh: &TriMesh) -> TriMesh {
    let p = mesh.positions().iter().map(|p| p.map(|c| f64::from(c as f32))).collect();
    TriMesh::from_raw(p, mesh.faces().to_vec()).expect("valid mesh")
}

/// OFF text.
pub fn to_off(mesh: &TriMesh) -> Vec<u8> {
    let mut s = format!("OFF\n{} {} 0\n", mesh.n_vertices(), mesh.n_faces());
    for p in mesh.positions() {
        s.push_str(&format!("{} {} {}\n", p[0], p[1], p[2]));
    }
    for f in mesh.faces() {
        s.push_str(&format!("3 {} {} {}\n", f[0], f[1], f[2]));
    }
    s.into_bytes()
}

/// ASCII PLY with float vertices.
pub fn to_ply_ascii(mesh: &TriMesh) -> Vec<u8> {
    let mut s = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
         element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        mesh.n_vertices(),
        mesh.n_faces()
    );
    // Printed as f64: exact for f32-representable values whether the reader parses the
    // declared `float` as f32 or as f64.
    for p in mesh.positions() {
        s.push_str(&format!("{} {} {}\n", p[0], p[1], p[2]));
    }
    for f in mesh.faces() {
        s.push_str(&format!("3 {} {} {}\n", f[0], f[1], f[2]));
    }
    s.into_bytes()
}

/// Binary little-endian PLY with float vertices.
pub fn to_ply_binary(mesh: &TriMesh) -> Vec<u8> {
    let mut out = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {}\nproperty float x\nproperty float y\n\
         property float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
        mesh.n_vertices(),
        mesh.n_faces()
    )
    .into_bytes();
    for p in mesh.positions() {
        for c in p {
            out.extend_from_slice(&(*c as f32).to_le_bytes());
        }
    }
    for f in mesh.faces() {
        out.push(3);
        for i in f {
            out.extend_from_slice(&(*i as i32).to_le_bytes());
        }
    }
    out
}

/// Wavefront OBJ.
pub fn to_obj(mesh: &TriMesh) -> Vec<u8> {
    let mut s = String::from("# tdsearch e2e\no shape\n");
    for p in mesh.positions() {
        s.push_str(&format!("v {} {} {}\n", p[0], p[1], p[2]));
    }
    for f in mesh.faces() {
        s.push_str(&format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1));
    }
    s.into_bytes()
}

/// Binary STL (a triangle soup; readers merge the duplicated corners).
pub fn to_stl_binary(mesh: &TriMesh) -> Vec<u8> {
    let mut out = vec![0u8; 80];
    out.extend_from_slice(&(mesh.n_faces() as u32).to_le_bytes());
    let p = mesh.positions();
    for f in mesh.faces() {
        out.extend_from_slice(&[0u8; 12]);
        for &i in f {
            for c in p[i as usize] {
                out.extend_from_slice(&(c as f32).to_le_bytes());
            }
        }
        out.extend_from_slice(&[0u8; 2]);
    }
    out
}

/// A family of distinct small meshes (tori of different proportions and resolutions, spheres,
/// cylinders), each with a label naming its kind; about 400 to 1300 vertices each.
pub fn mesh_family(n: usize) -> Vec<(String, TriMesh)> {
    (0..n)
        .map(|i| {
            let j = i / 3;
            match i % 3 {
                0 => (
                    "torus".to_string(),
                    primitives::torus_sized(24 + j, 16 + j % 4, 1.0, 0.25 + 0.03 * j as f64),
                ),
                1 => ("sphere".to_string(), {
                    let s = primitives::geodesic_sphere(3);
                    let k = 1.0 + 0.05 * j as f64;
                    let p = s.positions().iter().map(|p| [p[0] * k, p[1], p[2] / k]).collect();
                    TriMesh::from_raw(p, s.faces().to_vec()).expect("valid")
                }),
                _ => (
                    "cylinder".to_string(),
                    primitives::cylinder_sized(24 + j, 12 + j % 3, 0.5, 1.0 + 0.1 * j as f64),
                ),
            }
        })
        .map(|(l, m)| (l, f32_exact(&m)))
        .collect()
}

/// A config for tests: port 0 on loopback, `dir` as data directory, one worker, small limits.
pub fn test_config(dir: &Path) -> Config {
    let mut c = Config::default();
    c.server.listen = "127.0.0.1:0".parse().expect("addr");
    c.store.data_dir = dir.to_path_buf();
    c.workers.count = 1;
    c.server.max_k = 50;
    c.server.request_timeout_secs = 60.0;
    c
}

/// The log filter of the test servers and workers: `TDSEARCH_TEST_LOG`, default
/// `warn,tdsearch_nats=info`.
pub fn test_log_filter() -> String {
    std::env::var("TDSEARCH_TEST_LOG").unwrap_or_else(|_| "warn,tdsearch_nats=info".into())
}

/// Sends the in-process servers' logs to the test's captured output (printed only when the test
/// fails), filtered by [`test_log_filter`]. Without it
/// an in-process server logs nothing at all. Once per test binary; later calls do nothing.
pub fn log_to_test_output() {
    use tracing_subscriber::EnvFilter;
    let _ = tracing_subscriber::fmt()
        .with_env_filter(EnvFilter::new(test_log_filter()))
        .with_test_writer()
        .with_thread_names(true)
        .try_init();
}

/// An in-process server (the real `Application` on port 0) running on its own runtime thread.
pub struct TestServer {
    /// `http://127.0.0.1:PORT`.
    pub base: String,
    handle: ShutdownHandle,
    thread: Option<std::thread::JoinHandle<anyhow::Result<()>>>,
}

impl TestServer {
    /// Builds and starts the application; panics if it cannot start.
    pub fn start(config: Config) -> Self {
        Self::try_start(config).expect("server starts")
    }

    /// Builds and starts the application.
    pub fn try_start(config: Config) -> anyhow::Result<Self> {
        log_to_test_output();
        let (tx, rx) = std::sync::mpsc::channel();
        let thread = std::thread::spawn(move || -> anyhow::Result<()> {
            let rt = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(2)
                .enable_all()
                .build()?;
            rt.block_on(async move {
                match Application::build(config).await {
                    Ok(app) => {
                        let _ = tx.send(Ok((app.local_addr(), app.shutdown_handle())));
                        app.run_until_stopped().await
                    }
                    Err(e) => {
                        let msg = format!("{e:#}");
                        let _ = tx.send(Err(e));
                        anyhow::bail!(msg)
                    }
                }
            })
        });
        let (addr, handle) = rx.recv()??;
        Ok(Self { base: format!("http://{addr}"), handle, thread: Some(thread) })
    }

    /// The full URL of `path`.
    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// Graceful shutdown; waits for the server thread.
    pub fn stop(mut self) {
        self.stop_inner();
    }

    fn stop_inner(&mut self) {
        self.handle.shutdown();
        if let Some(t) = self.thread.take() {
            match t.join() {
                Ok(Ok(())) => {}
                Ok(Err(e)) => panic!("server stopped with an error: {e:#}"),
                Err(_) => panic!("server thread panicked"),
            }
        }
    }
}

impl Drop for TestServer {
    fn drop(&mut self) {
        if self.thread.is_some() && !std::thread::panicking() {
            self.stop_inner();
        } else if self.thread.is_some() {
            self.handle.shutdown();
        }
    }
}

/// How the child-process server is started.
#[derive(Debug, Clone)]
pub enum ServerExe {
    /// The real `tdsearch` binary.
    Binary(PathBuf),
    /// This test executable re-run as a server (when no up-to-date binary is found).
    SelfExec(PathBuf),
}

/// The `tdsearch` binary next to the test executable's profile directory
/// (`target/<profile>/tdsearch`, built by `cargo build -p tdsearch`, as `scripts/test.sh`
/// does), or `$TDSEARCH_BIN`, when it is at least as new as every file it is built from
/// (`crates/*/src`, `config/`, `web/`). Otherwise, or when `$TDSEARCH_E2E_SELF_EXEC` is
/// set, the test executable itself serves (see [`child_server_main`]): it was built from the
/// current sources by definition.
pub fn server_exe() -> ServerExe {
    let me = std::env::current_exe().expect("current exe");
    if std::env::var_os("TDSEARCH_E2E_SELF_EXEC").is_some() {
        return ServerExe::SelfExec(me);
    }
    match tdsearch_binary() {
        Ok(bin) => ServerExe::Binary(bin),
        Err(_) => ServerExe::SelfExec(me),
    }
}

/// The up-to-date `tdsearch` binary (see [`server_exe`]), or why there is none: missing, or
/// older than the named source file.
pub fn tdsearch_binary() -> Result<PathBuf, String> {
    let bin = match std::env::var("TDSEARCH_BIN") {
        Ok(p) => PathBuf::from(p),
        Err(_) => {
            let me = std::env::current_exe().map_err(|e| format!("current exe: {e}"))?;
            me.parent()
                .and_then(Path::parent)
                .map(|profile| profile.join(format!("tdsearch{}", std::env::consts::EXE_SUFFIX)))
                .ok_or("no profile directory above the test executable")?
        }
    };
    let built = bin.metadata().and_then(|m| m.modified()).map_err(|e| {
        format!("{}: {e} (build it: cargo build --profile ci -p tdsearch)", bin.display())
    })?;
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    // What the binary is built from (a change there makes cargo relink it): every crate's
    // `src/`, the embedded config and web page. Tests, benches and examples are not in it.
    let crates = std::fs::read_dir(root.join("crates"))
        .map_err(|e| format!("crates/: {e}"))?
        .flatten()
        .map(|c| c.path().join("src"));
    let sources: Vec<PathBuf> = crates.chain([root.join("config"), root.join("web")]).collect();
    for dir in sources {
        if let Some(newer) = newest_file(&dir).filter(|(t, _)| *t > built) {
            return Err(format!(
                "{} is older than {} (rebuild: cargo build --profile ci -p tdsearch)",
                bin.display(),
                newer.1.display()
            ));
        }
    }
    Ok(bin)
}

/// The most recently modified file below `path` (or `path` itself), skipping `target`.
fn newest_file(path: &Path) -> Option<(std::time::SystemTime, PathBuf)> {
    let meta = std::fs::metadata(path).ok()?;
    if meta.is_file() {
        return Some((meta.modified().ok()?, path.to_path_buf()));
    }
    let mut best: Option<(std::time::SystemTime, PathBuf)> = None;
    for entry in std::fs::read_dir(path).ok()?.flatten() {
        if entry.file_name() == "target" || entry.file_name() == "node_modules" {
            continue;
        }
        if let Some(c) = newest_file(&entry.path()) {
            if best.as_ref().is_none_or(|b| c.0 > b.0) {
                best = Some(c);
            }
        }
    }
    best
}

/// Environment variable that makes the test executable act as a server (self-exec mode).
pub const CHILD_ENV: &str = "TDSEARCH_E2E_CHILD_SERVER";

/// Body of the `__child_server` test: when [`CHILD_ENV`] is set, runs the service from the
/// environment's configuration exactly as `tdsearch serve` does, printing the same
/// `tdsearch listening on http://ADDR` line.
pub fn child_server_main() {
    if std::env::var_os(CHILD_ENV).is_none() {
        return;
    }
    let config = Config::load(None, std::env::vars()).expect("config");
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build().expect("runtime");
    rt.block_on(async move {
        let app = Application::build(config).await.expect("build");
        println!("tdsearch listening on http://{}", app.local_addr());
        app.run_until_stopped().await.expect("run");
    });
}

/// A server in a child process, killable with SIGKILL.
pub struct ChildServer {
    /// `http://127.0.0.1:PORT`.
    pub base: String,
    child: Child,
}

impl ChildServer {
    /// Starts `tdsearch serve --listen 127.0.0.1:0 --data DIR` with `env` as extra
    /// `TDSEARCH__...` overrides, and waits for its "listening" line.
    pub fn spawn(dir: &Path, env: &[(&str, &str)]) -> Self {
        let exe = server_exe();
        eprintln!("child server: {exe:?}");
        let mut cmd = match exe {
            ServerExe::Binary(bin) => {
                let mut c = Command::new(bin);
                c.args(["serve", "--listen", "127.0.0.1:0", "--data"]).arg(dir);
                c
            }
            ServerExe::SelfExec(me) => {
                let mut c = Command::new(me);
                c.args([
                    "--exact",
                    "__child_server",
                    "--ignored",
                    "--nocapture",
                    "--test-threads",
                    "1",
                ])
                .env(CHILD_ENV, "1")
                .env("TDSEARCH__SERVER__LISTEN", "127.0.0.1:0")
                .env("TDSEARCH__STORE__DATA_DIR", dir);
                c
            }
        };
        cmd.envs(env.iter().copied())
            .env("RUST_LOG", test_log_filter())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        let mut child = cmd.spawn().expect("spawn server");
        // Its log into the test's captured output (printed when it fails), not the terminal.
        let stderr = child.stderr.take().expect("stderr");
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                eprintln!("[child server] {line}");
            }
        });
        let stdout = child.stdout.take().expect("stdout");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut lines = BufReader::new(stdout).lines();
            while let Some(Ok(line)) = lines.next() {
                // (libtest may print "test __child_server ... " before it on the same line)
                if let Some(at) = line.find("tdsearch listening on ") {
                    let url = line[at + "tdsearch listening on ".len()..].trim();
                    let _ = tx.send(url.to_string());
                }
            }
        });
        let Ok(base) = rx.recv_timeout(Duration::from_secs(60)) else {
            let _ = child.kill();
            panic!("the server did not print its address within 60 s");
        };
        Self { base, child }
    }

    /// The full URL of `path`.
    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// SIGKILL, then reap.
    pub fn kill9(mut self) {
        self.child.kill().expect("kill");
        let _ = self.child.wait();
    }

    /// SIGTERM (graceful), then wait up to `timeout` for the exit status.
    pub fn terminate(mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let pid = self.child.id().to_string();
        let _ = Command::new("kill").args(["-TERM", &pid]).status();
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Ok(Some(s)) = self.child.try_wait() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        None
    }
}

impl Drop for ChildServer {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A blocking HTTP client with a generous timeout.
pub fn client() -> reqwest::blocking::Client {
    reqwest::blocking::Client::builder().timeout(Duration::from_secs(120)).build().expect("client")
}

/// Uploads raw bytes with a Content-Type; returns status and JSON body.
pub fn upload(
    c: &reqwest::blocking::Client,
    base: &str,
    query: &str,
    content_type: &str,
    bytes: Vec<u8>,
) -> (u16, Value) {
    let r = c
        .post(format!("{base}/v1/shapes{query}"))
        .header("content-type", content_type)
        .body(bytes)
        .send()
        .expect("upload");
    let status = r.status().as_u16();
    (status, r.json().unwrap_or(Value::Null))
}

/// GETs JSON; returns status and body.
pub fn get_json(c: &reqwest::blocking::Client, url: &str) -> (u16, Value) {
    let r = c.get(url).send().expect("get");
    let status = r.status().as_u16();
    (status, r.json().unwrap_or(Value::Null))
}

/// Polls `GET /v1/shapes/{id}` until its status is `ready` or `failed`, or `timeout`.
pub fn wait_done(c: &reqwest::blocking::Client, base: &str, id: &str, timeout: Duration) -> Value {
    let deadline = Instant::now() + timeout;
    loop {
        let (s, v) = get_json(c, &format!("{base}/v1/shapes/{id}"));
        assert_eq!(s, 200, "GET shape {id}: {v}");
        let st = v["status"].as_str().unwrap_or("").to_string();
        if st == "ready" || st == "failed" {
            return v;
        }
        assert!(Instant::now() < deadline, "shape {id} still {st} after {timeout:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// No response so far had a status the OpenAPI document does not declare for its route
/// (`tdsearch_http_undocumented_responses_total`, crates/server/src/contract.rs). `/metrics`
/// needs an admin key when keys are configured: pass it, or the check would read nothing.
pub fn assert_contract_held(c: &reqwest::blocking::Client, base: &str, admin_key: Option<&str>) {
    let mut req = c.get(format!("{base}/metrics"));
    if let Some(k) = admin_key {
        req = req.bearer_auth(k);
    }
    let r = req.send().expect("GET /metrics");
    assert_eq!(r.status().as_u16(), 200, "GET /metrics");
    let m = r.text().expect("metrics text");
    assert!(m.contains("tdsearch_http_requests_total"), "metrics without request counts:\n{m}");
    let undocumented: Vec<&str> = m
        .lines()
        .filter(|l| l.starts_with("tdsearch_http_undocumented_responses_total{"))
        .collect();
    assert!(
        undocumented.is_empty(),
        "responses the OpenAPI document does not declare:\n{}",
        undocumented.join("\n")
    );
}

/// Asserts that a response body has the error shape with `code`.
pub fn assert_error(v: &Value, code: &str) {
    assert_eq!(v["error"]["code"].as_str(), Some(code), "body: {v}");
    assert!(v["error"]["message"].as_str().is_some_and(|m| !m.is_empty()), "body: {v}");
}

/// L2 distance in f64.
pub fn l2(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

/// A JSON array of numbers as `Vec<f64>`.
pub fn floats(v: &Value) -> Vec<f64> {
    v.as_array().map(|a| a.iter().filter_map(Value::as_f64).collect()).unwrap_or_default()
}

/// A binary glTF (GLB) of `mesh`: one indexed triangle primitive (f32 positions, u32 indices)
/// drawn by one root node with `translation` and a uniform `scale`.
pub fn to_glb(mesh: &TriMesh, translation: [f64; 3], scale: f64) -> Vec<u8> {
    let mut bin: Vec<u8> =
        mesh.positions().iter().flatten().flat_map(|&c| (c as f32).to_le_bytes()).collect();
    let pos_len = bin.len();
    bin.extend(mesh.faces().iter().flatten().flat_map(|i| i.to_le_bytes()));
    let idx_len = bin.len() - pos_len;
    let (lo, hi) = mesh.bounding_box();
    let json = serde_json::json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "translation": translation, "scale": [scale, scale, scale]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "mode": 4}]}],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": pos_len},
            {"buffer": 0, "byteOffset": pos_len, "byteLength": idx_len}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "type": "VEC3",
             "count": mesh.n_vertices(), "min": lo, "max": hi},
            {"bufferView": 1, "componentType": 5125, "type": "SCALAR", "count": 3 * mesh.n_faces()}
        ]
    });
    let mut j = serde_json::to_vec(&json).expect("json");
    while j.len() % 4 != 0 {
        j.push(b' ');
    }
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let mut out = b"glTF".to_vec();
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&((12 + 8 + j.len() + 8 + bin.len()) as u32).to_le_bytes());
    out.extend_from_slice(&(j.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&j);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin);
    out
}

/// An ASCII PLY point cloud of `mesh`'s vertices (a `vertex` element, no `face` element).
pub fn to_ply_points(mesh: &TriMesh) -> Vec<u8> {
    let mut s = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
        mesh.n_vertices()
    );
    for p in mesh.positions() {
        s.push_str(&format!("{} {} {}\n", p[0] as f32, p[1] as f32, p[2] as f32));
    }
    s.into_bytes()
}
