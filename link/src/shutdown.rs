//! Orderly shutdown for the binaries: SIGINT and SIGTERM set a flag the main loop polls, and
//! optionally so does the end of standard input. The `sitl` launcher gives each child a pipe on
//! stdin and closes it to stop the child; if the launcher itself is killed, the pipe closes too,
//! so no child outlives it.

use std::io::Read;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Installs the handlers and returns the flag.
pub fn install(watch_stdin: bool) -> std::io::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))?;
    }
    if watch_stdin {
        let flag = Arc::clone(&stop);
        std::thread::Builder::new()
            .name("stdin-watch".into())
            .spawn(move || {
                let mut buf = [0u8; 64];
                let mut stdin = std::io::stdin();
                while matches!(stdin.read(&mut buf), Ok(n) if n > 0) {}
                flag.store(true, Ordering::Relaxed);
            })?;
    }
    Ok(stop)
}
