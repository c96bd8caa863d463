//! Listening on this host's address inside a subnet (`--listen-subnet CIDR:PORT`).
//!
//! Zenoh's gossip advertises every locator a peer listens on, and a peer listening on
//! `0.0.0.0` advertises one locator per interface. On a host with several networks — a
//! container on a physics network and a team network — its peers then link over whichever
//! network they reach it on first, and cutting one network no longer cuts them off. Listening on
//! the address the host has inside one subnet keeps each kind of traffic on its own network.
//! The address is read from the interfaces (`getifaddrs`) when the session opens, so a container
//! started from an image without a shell needs nothing to find it, and the same command line
//! fits every replica of a scaled service.

use std::fmt;
use std::net::IpAddr;
use std::str::FromStr;

/// An IP subnet, `ADDR/LEN` (IPv4 or IPv6).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Subnet {
    addr: IpAddr,
    len: u8,
}

impl Subnet {
    /// Whether `ip` lies inside the subnet (an IPv4 address is never inside an IPv6 subnet).
    pub fn contains(&self, ip: IpAddr) -> bool {
        match (self.addr, ip) {
            (IpAddr::V4(net), IpAddr::V4(ip)) => prefix_eq(&net.octets(), &ip.octets(), self.len),
            (IpAddr::V6(net), IpAddr::V6(ip)) => prefix_eq(&net.octets(), &ip.octets(), self.len),
            _ => false,
        }
    }
}

/// Whether the first `len` bits of `a` and `b` agree.
fn prefix_eq(a: &[u8], b: &[u8], len: u8) -> bool {
    let (whole, rest) = ((len / 8) as usize, len % 8);
    if a[..whole] != b[..whole] {
        return false;
    }
    rest == 0 || {
        let mask = 0xffu8 << (8 - rest);
        a[whole] & mask == b[whole] & mask
    }
}

/// A subnet or `--listen-subnet` value that is not one, or a host with no address in it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct SubnetError(pub String);

impl From<String> for SubnetError {
    fn from(s: String) -> SubnetError {
        SubnetError(s)
    }
}

impl FromStr for Subnet {
    type Err = SubnetError;
    fn from_str(s: &str) -> Result<Subnet, SubnetError> {
        let (addr, len) = s.split_once('/').ok_or_else(|| format!("{s:?} is not ADDR/LEN"))?;
        let addr: IpAddr = addr.parse().map_err(|_| format!("{addr:?} is not an IP address"))?;
        let max = if addr.is_ipv4() { 32 } else { 128 };
        let len: u8 = len
            .parse()
            .ok()
            .filter(|&l| l <= max)
            .ok_or_else(|| format!("prefix length {len:?} is not in 0..={max}"))?;
        Ok(Subnet { addr, len })
    }
}

impl fmt::Display for Subnet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.addr, self.len)
    }
}

/// A `--listen-subnet` value: listen on TCP `port` of this host's address(es) inside `subnet`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SubnetListen {
    pub subnet: Subnet,
    pub port: u16,
}

impl FromStr for SubnetListen {
    type Err = SubnetError;
    /// `CIDR:PORT`, e.g. `10.77.2.0/24:7448` or `fd00:77::/64:7448` (the port follows the last
    /// colon).
    fn from_str(s: &str) -> Result<SubnetListen, SubnetError> {
        let (cidr, port) = s.rsplit_once(':').ok_or_else(|| format!("{s:?} is not CIDR:PORT"))?;
        let port = port.parse().map_err(|_| format!("{port:?} is not a port number"))?;
        Ok(SubnetListen { subnet: cidr.parse()?, port })
    }
}

impl SubnetListen {
    /// The TCP endpoints on every address of `local` inside the subnet, or an error naming the
    /// addresses this host does have when none is inside.
    pub fn endpoints(&self, local: &[IpAddr]) -> Result<Vec<String>, SubnetError> {
        self.endpoints_of("tcp", local)
    }

    /// As [`SubnetListen::endpoints`], for the protocol `proto`.
    pub fn endpoints_of(&self, proto: &str, local: &[IpAddr]) -> Result<Vec<String>, SubnetError> {
        let eps: Vec<String> = local
            .iter()
            .filter(|ip| self.subnet.contains(**ip))
            .map(|ip| match ip {
                IpAddr::V4(a) => format!("{proto}/{a}:{}", self.port),
                IpAddr::V6(a) => format!("{proto}/[{a}]:{}", self.port),
            })
            .collect();
        if eps.is_empty() {
            let have: Vec<String> = local.iter().map(ToString::to_string).collect();
            return Err(SubnetError(format!(
                "this host has no address inside {} (it has {})",
                self.subnet,
                have.join(", ")
            )));
        }
        Ok(eps)
    }
}

/// The IP addresses of this host's interfaces, in the order the kernel lists them.
pub fn local_addrs() -> Result<Vec<IpAddr>, SubnetError> {
    let ifs = nix::ifaddrs::getifaddrs().map_err(|e| SubnetError(format!("listing the network interfaces: {e}")))?;
    let mut out = Vec::new();
    for a in ifs {
        let Some(addr) = a.address else { continue };
        if let Some(v4) = addr.as_sockaddr_in() {
            out.push(IpAddr::V4(v4.ip()));
        } else if let Some(v6) = addr.as_sockaddr_in6() {
            out.push(IpAddr::V6(v6.ip()));
        }
    }
    out.dedup();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ips(list: &[&str]) -> Vec<IpAddr> {
        list.iter().map(|s| s.parse().unwrap()).collect()
    }

    #[test]
    fn subnet_membership_follows_the_prefix() {
        let s: Subnet = "10.77.2.0/24".parse().unwrap();
        assert!(s.contains("10.77.2.9".parse().unwrap()));
        assert!(!s.contains("10.77.3.9".parse().unwrap()));
        let s: Subnet = "172.16.0.0/12".parse().unwrap();
        assert!(s.contains("172.31.255.1".parse().unwrap()));
        assert!(!s.contains("172.32.0.1".parse().unwrap()));
        let all: Subnet = "0.0.0.0/0".parse().unwrap();
        assert!(all.contains("192.0.2.1".parse().unwrap()));
        assert!(!all.contains("::1".parse().unwrap()), "an IPv4 subnet holds no IPv6 address");
        let v6: Subnet = "fd00:77::/64".parse().unwrap();
        assert!(v6.contains("fd00:77::5".parse().unwrap()));
        assert!(!v6.contains("fd00:78::5".parse().unwrap()));
    }

    #[test]
    fn malformed_values_are_refused() {
        for bad in ["10.0.0.0/24", "10.0.0.0:7447", "10.0.0.0/33:7447", "x/8:1", "10.0.0.0/8:99999"] {
            assert!(bad.parse::<SubnetListen>().is_err(), "{bad} accepted");
        }
        let ok: SubnetListen = "fd00:77::/64:7448".parse().unwrap();
        assert_eq!(ok.port, 7448);
    }

    #[test]
    fn endpoints_are_the_addresses_inside_the_subnet() {
        let l: SubnetListen = "10.77.2.0/24:7448".parse().unwrap();
        let local = ips(&["127.0.0.1", "10.77.1.4", "10.77.2.7", "fd00:77::7"]);
        assert_eq!(l.endpoints(&local).unwrap(), vec!["tcp/10.77.2.7:7448".to_string()]);
        let l6: SubnetListen = "fd00:77::/64:7448".parse().unwrap();
        assert_eq!(l6.endpoints(&local).unwrap(), vec!["tcp/[fd00:77::7]:7448".to_string()]);
        let none: SubnetListen = "10.99.0.0/16:1".parse().unwrap();
        let e = none.endpoints(&local).unwrap_err();
        assert!(e.0.contains("10.99.0.0/16") && e.0.contains("10.77.2.7"), "{e}");
    }

    #[test]
    fn this_host_has_its_loopback_address() {
        let local = local_addrs().unwrap();
        let l: SubnetListen = "127.0.0.0/8:7447".parse().unwrap();
        assert!(l.endpoints(&local).unwrap().contains(&"tcp/127.0.0.1:7447".to_string()), "{local:?}");
    }
}
