//! Authenticated, encrypted bridges: Zenoh's TLS transport with mutual
//! authentication, access control restricting the other side to its key
//! expressions, the endpoints' rules, the certificates, and the count of
//! refused connections.
//!
//! - **mTLS.** With `[bridge.tls]` both sides present a certificate signed by
//!   the one CA in `ca`; a peer without one, or with one from another CA, or
//!   speaking plain TCP, fails the handshake and never opens a session. Only TLS
//!   links are allowed (`transport/link/protocols = ["tls"]`).
//! - **Access control.** Default deny: the peer whose certificate's common name
//!   is `peer_name` may put only on the keys this side receives (its
//!   `from-zenoh` routes), subscribe only to the keys this side sends, and hold
//!   only its own liveliness token; nothing else crosses, from anyone.
//! - **Endpoints.** `tcp/` or `tls/` `<host>:<port>`, checked strictly. A
//!   non-loopback endpoint must be `tls/`: anyone who reaches a plain TCP port
//!   could announce a controller and drive the plant. Plain TCP on loopback stays
//!   allowed for development, and the bridge says so when it starts.
//! - **Refusals are counted.** Zenoh reports each failed TLS handshake on a
//!   listener as one WARN event of target `zenoh_link_tls::unicast`; the
//!   [`RefusalCounter`] layer (installed by `maglev`'s `main`) counts them, and the
//!   bridge's statistics carry the count (`refused_connections`); a session of a
//!   peer with a certificate of the CA but another common name (one INFO of
//!   Zenoh's access control) is counted as `denied_peers`.

use std::net::IpAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use maglev_runtime::validate::Checker;
use serde::{Deserialize, Serialize};

use crate::{BridgeConfig, Direction, Side};

/// `[bridge.tls]`: mutual TLS between the two bridges. Paths are relative to the
/// config file's folder (or absolute). `maglev bridge certs DIR` makes a set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsConfig {
    /// The CA certificate (PEM) both sides' certificates are signed by. Required.
    pub ca: PathBuf,
    /// This side's certificate (PEM), signed by `ca`; on a listening side its
    /// subject alternative names must include the address the other side
    /// connects to. Required.
    pub certificate: PathBuf,
    /// This side's private key (PEM, PKCS#8 or SEC1; keep it mode 0600). Required.
    pub private_key: PathBuf,
    /// The common name the other side's certificate must carry
    /// (`maglev bridge certs` makes `maglev-plant` and `maglev-remote`). Required.
    pub peer_name: String,
}

impl TlsConfig {
    /// The paths resolved against `base` (the config file's folder).
    pub fn resolved(&self, base: &Path) -> TlsConfig {
        let r = |p: &Path| {
            if p.is_absolute() {
                p.to_path_buf()
            } else {
                base.join(p)
            }
        };
        TlsConfig {
            ca: r(&self.ca),
            certificate: r(&self.certificate),
            private_key: r(&self.private_key),
            peer_name: self.peer_name.clone(),
        }
    }

    /// Each file exists and is a regular file (read by Zenoh when the session
    /// opens; an error here names the key and the path).
    pub fn check_files(&self) -> anyhow::Result<()> {
        for (key, p) in [
            ("ca", &self.ca),
            ("certificate", &self.certificate),
            ("private_key", &self.private_key),
        ] {
            match std::fs::metadata(p) {
                Ok(m) if m.is_file() => {}
                Ok(_) => anyhow::bail!("[bridge.tls] {key} = {}: not a regular file", p.display()),
                Err(e) => anyhow::bail!("[bridge.tls] {key} = {}: {e}", p.display()),
            }
        }
        Ok(())
    }
}

/// An endpoint split into its parts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint {
    /// `tcp` or `tls`.
    pub proto: String,
    /// The host: an IP address or a DNS name.
    pub host: String,
    /// The port.
    pub port: u16,
}

impl Endpoint {
    /// Whether the host is this machine only (127.0.0.0/8, ::1, `localhost`).
    pub fn is_loopback(&self) -> bool {
        self.host == "localhost"
            || self
                .host
                .trim_start_matches('[')
                .trim_end_matches(']')
                .parse::<IpAddr>()
                .is_ok_and(|ip| ip.is_loopback())
    }
}

fn dns_name_ok(h: &str) -> bool {
    // A name whose last label is all digits is a mistyped address (999.1.1.1).
    let numeric_tld = h
        .rsplit('.')
        .next()
        .is_some_and(|l| !l.is_empty() && l.chars().all(|c| c.is_ascii_digit()));
    !numeric_tld
        && h.len() <= 253
        && h.split('.').all(|l| {
            !l.is_empty()
                && l.len() <= 63
                && l.chars().all(|c| c.is_ascii_alphanumeric() || c == '-')
                && !l.starts_with('-')
                && !l.ends_with('-')
        })
}

/// Parses `tcp/<host>:<port>` or `tls/<host>:<port>`; the error says what is
/// wrong with it.
pub fn parse_endpoint(e: &str) -> Result<Endpoint, String> {
    let Some((proto, rest)) = e.split_once('/') else {
        return Err("must be tcp/<host>:<port> or tls/<host>:<port>".into());
    };
    if proto != "tcp" && proto != "tls" {
        return Err(format!(
            "protocol {proto:?}: this build has tcp/ (loopback only) and tls/"
        ));
    }
    let Some((host, port)) = rest.rsplit_once(':') else {
        return Err("has no :<port>".into());
    };
    let port: u16 = port
        .parse()
        .map_err(|_| format!("port {port:?} is not a number from 0 to 65535"))?;
    let bare = host.strip_prefix('[').and_then(|h| h.strip_suffix(']'));
    let host_ok = match bare {
        Some(v6) => v6.parse::<std::net::Ipv6Addr>().is_ok(),
        None => host.parse::<std::net::Ipv4Addr>().is_ok() || dns_name_ok(host),
    };
    if !host_ok {
        return Err(format!(
            "host {host:?} is not an IPv4 address, a [bracketed] IPv6 address or a DNS name"
        ));
    }
    Ok(Endpoint {
        proto: proto.into(),
        host: host.into(),
        port,
    })
}

/// Checks `[bridge] listen` and `connect` and `[bridge.tls]` together.
pub(crate) fn validate(b: &BridgeConfig, c: &mut Checker) {
    let all = b
        .listen
        .iter()
        .map(|e| ("listen", e, true))
        .chain(b.connect.iter().map(|e| ("connect", e, false)));
    for (i, (key, e, listens)) in all.enumerate() {
        let field = format!("{key}[{}]", if listens { i } else { i - b.listen.len() });
        match parse_endpoint(e) {
            Err(why) => c.require(false, &field, format!("{e:?}"), &why),
            Ok(ep) => {
                c.require(
                    listens || ep.port != 0,
                    &field,
                    format!("{e:?}"),
                    "port 0 only listens (on a free port); a connect needs the port",
                );
                c.require(
                    ep.proto == "tls" || ep.is_loopback(),
                    &field,
                    format!("{e:?}"),
                    "is not loopback: off this machine a bridge must use tls/ with [bridge.tls] \
                     (anyone who reaches a plain TCP port could announce a controller and drive \
                     the plant); plain tcp/ is allowed on 127.0.0.1, ::1 or localhost only",
                );
                c.require(
                    ep.proto == "tcp" || b.tls.is_some(),
                    &field,
                    format!("{e:?}"),
                    "tls/ needs [bridge.tls] (ca, certificate, private_key, peer_name)",
                );
                c.require(
                    ep.proto == "tls" || b.tls.is_none(),
                    &field,
                    format!("{e:?}"),
                    "with [bridge.tls] every endpoint is tls/ (plain TCP links are refused)",
                );
            }
        }
    }
    if let Some(t) = &b.tls {
        c.require(
            !t.peer_name.is_empty()
                && t.peer_name
                    .chars()
                    .all(|ch| ch.is_ascii_graphic() && ch != '"' && ch != '\\'),
            "tls.peer_name",
            format!("{:?}", t.peer_name),
            "must be the other side's certificate common name (printable ASCII, no quotes)",
        );
    }
}

/// Whether this config uses plain TCP (loopback only, for development).
pub fn plain_tcp(b: &BridgeConfig) -> bool {
    b.tls.is_none() && !(b.listen.is_empty() && b.connect.is_empty())
}

/// The key expressions of `b` that this side sends and receives (under `base`),
/// and the liveliness keys of this side and of the other.
fn keys(b: &BridgeConfig, base: &str) -> (Vec<String>, Vec<String>, String, String) {
    let of = |d: Direction| -> Vec<String> {
        b.streams
            .iter()
            .filter(|r| r.direction == d)
            .map(|r| format!("{base}/{}", r.stream))
            .collect()
    };
    let (mine, theirs) = match b.side {
        Side::Plant => ("plant", "controller"),
        Side::Remote => ("controller", "plant"),
    };
    (
        of(Direction::ToZenoh),
        of(Direction::FromZenoh),
        format!("{base}/alive/{mine}"),
        format!("{base}/alive/{theirs}"),
    )
}

/// The `access_control` section: default deny; the peer `peer_name`, over TLS,
/// may put on what this side receives, subscribe to what it sends, and hold its
/// own liveliness token.
pub fn access_control(b: &BridgeConfig, base: &str, peer_name: &str) -> serde_json::Value {
    let (send, recv, my_alive, their_alive) = keys(b, base);
    let alive_all = format!("{base}/alive/*");
    let rule = |id: &str, flow: &str, msgs: &[&str], keys: &[String]| {
        serde_json::json!({
            "id": id, "permission": "allow", "flows": [flow],
            "messages": msgs, "key_exprs": keys,
        })
    };
    let mut rules = Vec::new();
    let mut ids = Vec::new();
    let mut add = |id: &str, flow: &str, msgs: &[&str], keys: Vec<String>| {
        if !keys.is_empty() {
            rules.push(rule(id, flow, msgs, &keys));
            ids.push(id.to_string());
        }
    };
    add("peer_puts", "ingress", &["put"], recv.clone());
    add("we_subscribe", "egress", &["declare_subscriber"], recv);
    add("we_put", "egress", &["put"], send.clone());
    add("peer_subscribes", "ingress", &["declare_subscriber"], send);
    add(
        "peer_token",
        "ingress",
        &["liveliness_token"],
        vec![their_alive],
    );
    add("our_token", "egress", &["liveliness_token"], vec![my_alive]);
    for flow in ["ingress", "egress"] {
        add(
            &format!("liveliness_{flow}"),
            flow,
            &["declare_liveliness_subscriber", "liveliness_query"],
            vec![alive_all.clone()],
        );
    }
    serde_json::json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [{ "id": "peer", "cert_common_names": [peer_name], "link_protocols": ["tls"] }],
        "policies": [{ "id": "peer", "rules": ids, "subjects": ["peer"] }],
    })
}

/// The Zenoh settings of `[bridge.tls]` as `(key, JSON5 value)` pairs.
pub fn zenoh_settings(
    t: &TlsConfig,
    b: &BridgeConfig,
    base: &str,
) -> anyhow::Result<Vec<(String, String)>> {
    let s = |p: &Path| serde_json::to_string(&p.to_string_lossy());
    let mut v = vec![
        (
            "transport/link/protocols".to_string(),
            "[\"tls\"]".to_string(),
        ),
        ("transport/link/tls/root_ca_certificate".into(), s(&t.ca)?),
        (
            "transport/link/tls/listen_certificate".into(),
            s(&t.certificate)?,
        ),
        (
            "transport/link/tls/listen_private_key".into(),
            s(&t.private_key)?,
        ),
        (
            "transport/link/tls/connect_certificate".into(),
            s(&t.certificate)?,
        ),
        (
            "transport/link/tls/connect_private_key".into(),
            s(&t.private_key)?,
        ),
        ("transport/link/tls/enable_mtls".into(), "true".into()),
        (
            "transport/link/tls/verify_name_on_connect".into(),
            "true".into(),
        ),
    ];
    v.push((
        "access_control".into(),
        access_control(b, base, &t.peer_name).to_string(),
    ));
    Ok(v)
}

/// Failed TLS handshakes seen by this process's listeners (see [`RefusalCounter`]).
pub static REFUSED: AtomicU64 = AtomicU64::new(0);
/// Sessions of peers that passed TLS (a certificate of the CA) but whose common
/// name is not `peer_name`: access control denies them everything.
pub static DENIED: AtomicU64 = AtomicU64::new(0);

/// A tracing layer counting Zenoh's failed-handshake events into [`REFUSED`].
/// Install it with a filter on target `zenoh_link_tls` at WARN ([`refusal_filter`]),
/// beside the formatting layer, so that `RUST_LOG` does not hide them from it.
#[derive(Debug, Default, Clone, Copy)]
pub struct RefusalCounter;

/// The filter for [`RefusalCounter`].
pub fn refusal_filter() -> tracing_subscriber::filter::Targets {
    tracing_subscriber::filter::Targets::new()
        .with_target("zenoh_link_tls", tracing::Level::WARN)
        .with_target(
            "zenoh::net::routing::interceptor::access_control",
            tracing::Level::INFO,
        )
}

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for RefusalCounter {
    fn on_event(&self, ev: &tracing::Event<'_>, _: tracing_subscriber::layer::Context<'_, S>) {
        // zenoh-link-tls 1.10 (unicast.rs, the accept loop): a handshake that
        // fails for any reason (another CA, no client certificate, plain TCP, a
        // timeout) is one WARN ending with this hint; the message is read only
        // for events of that target at WARN, never on a hot path.
        // zenoh 1.10 (access_control.rs): a session whose certificate matches no
        // subject is one INFO naming it, once per session.
        struct Msg(Option<&'static AtomicU64>);
        impl tracing::field::Visit for Msg {
            fn record_debug(&mut self, f: &tracing::field::Field, v: &dyn std::fmt::Debug) {
                if f.name() == "message" {
                    let text = format!("{v:?}");
                    if text.contains("increase the system open file limit") {
                        self.0 = Some(&REFUSED);
                    } else if text.contains("did not match any configured ACL subject") {
                        self.0 = Some(&DENIED);
                    }
                }
            }
        }
        let mut m = Msg(None);
        ev.record(&mut m);
        if let Some(counter) = m.0 {
            counter.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// A CA and the two sides' certificates, as PEM.
#[derive(Debug, Clone)]
pub struct CertSet {
    /// The CA certificate.
    pub ca: String,
    /// `(certificate, private key)` of the plant side, CN `maglev-plant`.
    pub plant: (String, String),
    /// `(certificate, private key)` of the remote side, CN `maglev-remote`.
    pub remote: (String, String),
}

/// The plant side's certificate common name.
pub const PLANT_NAME: &str = "maglev-plant";
/// The remote side's certificate common name.
pub const REMOTE_NAME: &str = "maglev-remote";

fn leaf(
    issuer: &rcgen::Issuer<'_, rcgen::KeyPair>,
    cn: &str,
    hosts: &[String],
) -> Result<(String, String), rcgen::Error> {
    use rcgen::{DnType, ExtendedKeyUsagePurpose, KeyUsagePurpose};
    // IP addresses become IP SANs, names DNS SANs (a connect to tls/<ip>:… is
    // checked against the IP SANs only).
    let mut p = rcgen::CertificateParams::new(hosts.to_vec())?;
    p.distinguished_name = rcgen::DistinguishedName::new();
    p.distinguished_name.push(DnType::CommonName, cn);
    p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    // A peer both listens and connects: it is a TLS server and client.
    p.extended_key_usages = vec![
        ExtendedKeyUsagePurpose::ServerAuth,
        ExtendedKeyUsagePurpose::ClientAuth,
    ];
    p.use_authority_key_identifier_extension = true;
    let key = rcgen::KeyPair::generate_for(&rcgen::PKCS_ECDSA_P256_SHA256)?;
    let cert = p.signed_by(&key, issuer)?;
    Ok((cert.pem(), key.serialize_pem()))
}

/// Makes a CA (common name `ca_name`) and a certificate for each side, valid for
/// `plant_hosts` and `remote_hosts` (IP addresses or DNS names the other side
/// connects to; loopback is always included). The CA's key is not kept: a new
/// set replaces the whole set.
pub fn make_certs(
    ca_name: &str,
    plant_hosts: &[String],
    remote_hosts: &[String],
) -> Result<CertSet, rcgen::Error> {
    use rcgen::{BasicConstraints, DnType, IsCa, KeyUsagePurpose};
    let mut p = rcgen::CertificateParams::new(Vec::<String>::new())?;
    p.distinguished_name = rcgen::DistinguishedName::new();
    p.distinguished_name.push(DnType::CommonName, ca_name);
    p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    p.key_usages = vec![
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::CrlSign,
        KeyUsagePurpose::DigitalSignature,
    ];
    let key = rcgen::KeyPair::generate_for(&rcgen::PKCS_ECDSA_P256_SHA256)?;
    let ca = p.self_signed(&key)?.pem();
    let issuer = rcgen::Issuer::new(p, key);
    let with_loopback = |h: &[String]| {
        let mut v = h.to_vec();
        for l in ["127.0.0.1", "localhost"] {
            if !v.iter().any(|x| x == l) {
                v.push(l.to_string());
            }
        }
        v
    };
    Ok(CertSet {
        ca,
        plant: leaf(&issuer, PLANT_NAME, &with_loopback(plant_hosts))?,
        remote: leaf(&issuer, REMOTE_NAME, &with_loopback(remote_hosts))?,
    })
}

/// Writes a [`CertSet`] into `dir` (`ca.pem`, `plant.pem`, `plant.key`,
/// `remote.pem`, `remote.key`; the keys mode 0600); a symbolic link there is
/// refused. Returns the paths written.
pub fn write_certs(dir: &Path, set: &CertSet) -> anyhow::Result<Vec<PathBuf>> {
    use maglev_runtime::files;
    files::dir(dir)?;
    let mut out = Vec::new();
    for (name, text, secret) in [
        ("ca.pem", &set.ca, false),
        ("plant.pem", &set.plant.0, false),
        ("plant.key", &set.plant.1, true),
        ("remote.pem", &set.remote.0, false),
        ("remote.key", &set.remote.1, true),
    ] {
        let p = dir.join(name);
        if secret {
            files::write_private(&p, text)?;
        } else {
            files::write(&p, text)?;
        }
        out.push(p);
    }
    Ok(out)
}

/// The `[bridge.tls]` of one side for certificates written by [`write_certs`]
/// into `dir`.
pub fn side_tls(dir: &Path, side: Side) -> TlsConfig {
    let (me, peer) = match side {
        Side::Plant => ("plant", REMOTE_NAME),
        Side::Remote => ("remote", PLANT_NAME),
    };
    TlsConfig {
        ca: dir.join("ca.pem"),
        certificate: dir.join(format!("{me}.pem")),
        private_key: dir.join(format!("{me}.key")),
        peer_name: peer.into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_parsed_strictly() {
        for bad in [
            "tcp/",
            "tcp/127.0.0.1:99999",
            "tcp/not a host!:1",
            "udp/1.2.3.4:5",
            "tcp/127.0.0.1",
            "tcp/-a.b:1",
            "tcp/999.1.1.1:80",
            "tcp/:8765",
            "tcp/[zz]:1",
        ] {
            assert!(parse_endpoint(bad).is_err(), "{bad}");
        }
        let e = parse_endpoint("tls/192.0.2.10:7447").unwrap();
        assert_eq!(
            (e.proto.as_str(), e.port, e.is_loopback()),
            ("tls", 7447, false)
        );
        assert!(parse_endpoint("tcp/127.0.0.1:0").unwrap().is_loopback());
        assert!(parse_endpoint("tcp/[::1]:7447").unwrap().is_loopback());
        assert!(parse_endpoint("tcp/localhost:7447").unwrap().is_loopback());
        assert!(!parse_endpoint("tcp/0.0.0.0:7447").unwrap().is_loopback());
    }

    #[test]
    fn certificates_are_made_with_both_names() {
        let set = make_certs("test CA", &["192.0.2.10".into()], &[]).unwrap();
        assert!(set.ca.starts_with("-----BEGIN CERTIFICATE-----"));
        assert!(set.plant.1.contains("PRIVATE KEY"));
        assert_ne!(set.plant.0, set.remote.0);
    }

    #[test]
    fn access_control_allows_only_the_routes() {
        let b = BridgeConfig {
            side: Side::Plant,
            streams: vec![
                crate::Route {
                    stream: "sensor".into(),
                    direction: Direction::ToZenoh,
                    every: 1,
                },
                crate::Route {
                    stream: "command".into(),
                    direction: Direction::FromZenoh,
                    every: 1,
                },
            ],
            ..BridgeConfig::default()
        };
        let acl = access_control(&b, "maglev/x", "maglev-remote");
        assert_eq!(acl["default_permission"], "deny");
        let rules = acl["rules"].as_array().unwrap();
        let find = |id: &str| rules.iter().find(|r| r["id"] == id).unwrap()["key_exprs"].clone();
        assert_eq!(find("peer_puts"), serde_json::json!(["maglev/x/command"]));
        assert_eq!(
            find("peer_subscribes"),
            serde_json::json!(["maglev/x/sensor"])
        );
        assert_eq!(
            find("peer_token"),
            serde_json::json!(["maglev/x/alive/controller"])
        );
        assert_eq!(acl["subjects"][0]["cert_common_names"][0], "maglev-remote");
    }
}
