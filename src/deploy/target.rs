//! The robot's address, decided before any socket opens: only IP literals (and `localhost`)
//! are accepted, so naming a robot never triggers a name lookup; a robot that is not on this
//! machine's loopback needs the operator's confirmation (or `--yes`).

use std::io::{BufRead, BufReader, Write};
use std::net::{IpAddr, Ipv4Addr, SocketAddr, TcpStream};
use std::time::Duration;

use crate::rtde::{DASHBOARD_PORT, RTDE_PORT, SCRIPT_PORT};

/// The controller's ports at one address.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Peer {
    pub rtde: SocketAddr,
    pub script: SocketAddr,
    pub dashboard: SocketAddr,
}

impl Peer {
    /// UR's standard ports at `ip`.
    pub fn standard(ip: IpAddr) -> Self {
        Peer {
            rtde: SocketAddr::new(ip, RTDE_PORT),
            script: SocketAddr::new(ip, SCRIPT_PORT),
            dashboard: SocketAddr::new(ip, DASHBOARD_PORT),
        }
    }
}

/// `--robot HOST`: an IPv4/IPv6 literal or `localhost`.
pub fn parse_host(host: &str) -> Result<IpAddr, String> {
    let h = host.trim();
    if h.eq_ignore_ascii_case("localhost") {
        return Ok(IpAddr::V4(Ipv4Addr::LOCALHOST));
    }
    let h = h.trim_start_matches('[').trim_end_matches(']');
    h.parse::<IpAddr>().map_err(|_| {
        format!(
            "'{host}' is not an IP address (give the robot's address, e.g. 192.168.1.10; \
             names are not looked up)"
        )
    })
}

/// Whether moving a robot at `ip` needs the operator's confirmation: everything but loopback.
pub fn needs_confirmation(ip: IpAddr) -> bool {
    !ip.is_loopback()
}

/// Send one dashboard command and return the reply line.
pub fn dashboard_command(addr: SocketAddr, cmd: &str) -> std::io::Result<String> {
    let s = TcpStream::connect_timeout(&addr, Duration::from_secs(2))?;
    s.set_read_timeout(Some(Duration::from_secs(5)))?;
    let mut w = s.try_clone()?;
    let mut r = BufReader::new(s);
    let mut banner = String::new();
    r.read_line(&mut banner)?;
    w.write_all(format!("{cmd}\n").as_bytes())?;
    let mut reply = String::new();
    r.read_line(&mut reply)?;
    let _ = w.write_all(b"quit\n");
    Ok(reply.trim().to_string())
}
