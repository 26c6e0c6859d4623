//! The dashboard server (port 29999): one text command per line, one reply line each, as a UR
//! controller answers them; `calm episode SEED` (twin only) starts a new episode.

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use super::state::TwinController;

pub fn serve(stream: TcpStream, c: &TwinController, stop: &AtomicBool) {
    let _ = stream.set_read_timeout(Some(Duration::from_millis(200)));
    let Ok(mut w) = stream.try_clone() else {
        return;
    };
    if w.write_all(b"Connected: Universal Robots Dashboard Server\n")
        .is_err()
    {
        return;
    }
    let mut r = BufReader::new(stream);
    let mut line = String::new();
    while !stop.load(Ordering::Relaxed) {
        line.clear();
        match r.read_line(&mut line) {
            Ok(0) => return,
            Ok(_) => {}
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                continue
            }
            Err(_) => return,
        }
        if line.len() > 1024 {
            let _ = w.write_all(b"Command too long\n");
            return;
        }
        let cmd = line.trim();
        let reply = if cmd == "quit" {
            let _ = w.write_all(b"Disconnected\n");
            return;
        } else if let Some(seed) = cmd.strip_prefix("calm episode ") {
            match seed.trim().parse::<u64>() {
                Ok(s) => match c.new_episode(s) {
                    Ok(b) => format!("calm episode {s} box {} {} {}", b[0], b[1], b[2]),
                    Err(e) => format!("calm episode failed: {e}"),
                },
                Err(_) => format!("Could not understand: '{cmd}'"),
            }
        } else {
            c.dashboard(cmd)
        };
        if w.write_all(format!("{reply}\n").as_bytes()).is_err() {
            return;
        }
    }
}
