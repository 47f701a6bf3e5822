//! TLS to the broker: Mosquitto's TLS listener with its own CA, asking for
//! a client certificate whose name is the broker user (so the same ACL
//! applies); nuni trusts the CA file and presents its certificate, the key
//! read as a secret.

use crate::broker::{Broker, Paho};
use crate::common::{self, Daemon, stderr_lines, wait_for};
use openssl::asn1::Asn1Time;
use openssl::bn::{BigNum, MsbOption};
use openssl::hash::MessageDigest;
use openssl::pkey::{PKey, Private};
use openssl::x509::extension::{BasicConstraints, KeyUsage, SubjectAlternativeName};
use openssl::x509::{X509, X509NameBuilder};
use std::path::Path;

/// A certificate for `cn` signed by `ca` (self-signed when `None`), its key.
fn cert(cn: &str, ca: Option<(&X509, &PKey<Private>)>, server: bool) -> (X509, PKey<Private>) {
    let key = PKey::from_rsa(openssl::rsa::Rsa::generate(2048).unwrap()).unwrap();
    let mut name = X509NameBuilder::new().unwrap();
    name.append_entry_by_text("CN", cn).unwrap();
    let name = name.build();
    let mut b = X509::builder().unwrap();
    b.set_version(2).unwrap();
    let mut serial = BigNum::new().unwrap();
    serial.rand(64, MsbOption::MAYBE_ZERO, false).unwrap();
    b.set_serial_number(&serial.to_asn1_integer().unwrap())
        .unwrap();
    b.set_subject_name(&name).unwrap();
    b.set_pubkey(&key).unwrap();
    b.set_not_before(&Asn1Time::days_from_now(0).unwrap())
        .unwrap();
    b.set_not_after(&Asn1Time::days_from_now(2).unwrap())
        .unwrap();
    match ca {
        None => {
            b.set_issuer_name(&name).unwrap();
            b.append_extension(BasicConstraints::new().critical().ca().build().unwrap())
                .unwrap();
            b.append_extension(KeyUsage::new().key_cert_sign().crl_sign().build().unwrap())
                .unwrap();
        }
        Some((ca, _)) => {
            b.set_issuer_name(ca.subject_name()).unwrap();
            b.append_extension(BasicConstraints::new().build().unwrap())
                .unwrap();
            if server {
                let ctx = b.x509v3_context(Some(ca), None);
                let san = SubjectAlternativeName::new()
                    .ip("127.0.0.1")
                    .dns("localhost")
                    .build(&ctx)
                    .unwrap();
                b.append_extension(san).unwrap();
            }
        }
    }
    let signer = ca.map_or(&key, |(_, k)| k);
    b.sign(signer, MessageDigest::sha256()).unwrap();
    (b.build(), key)
}

fn write(dir: &Path, name: &str, cert: &X509, key: &PKey<Private>) {
    std::fs::write(dir.join(format!("{name}.pem")), cert.to_pem().unwrap()).unwrap();
    std::fs::write(
        dir.join(format!("{name}.key")),
        key.private_key_to_pem_pkcs8().unwrap(),
    )
    .unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn nuni_talks_tls_with_a_client_certificate_and_refuses_a_broker_it_does_not_trust() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (ca, ca_key) = cert("nuni test CA", None, false);
    let (server, server_key) = cert("localhost", Some((&ca, &ca_key)), true);
    let (client, client_key) = cert("nuni", Some((&ca, &ca_key)), false);
    let (other_ca, other_key) = cert("someone else", None, false);
    write(d, "ca", &ca, &ca_key);
    write(d, "server", &server, &server_key);
    write(d, "client", &client, &client_key);
    write(d, "other-ca", &other_ca, &other_key);
    let tls_port = crate::broker::port();
    let tls = format!(
        "listener {tls_port} 127.0.0.1\ncafile {0}/ca.pem\ncertfile {0}/server.pem\nkeyfile {0}/server.key\nrequire_certificate true\nuse_identity_as_username true\n",
        d.display()
    );
    let broker = Broker::start_with(d, crate::broker::port(), &tls);
    let mut ha = Paho::start(broker.port, "ha", &["nuni/#"]);

    let run = |ca_file: &str, state: &str| {
        let cfg = d.join(format!("{state}.toml"));
        std::fs::write(
            &cfg,
            format!(
                "[daemon]\nstate_dir = \"{}/{state}\"\nroom = \"Room 12\"\n[api]\nlisten = \"127.0.0.1:0\"\n\
                 [mqtt]\nenabled = true\nbroker = \"mqtts://127.0.0.1:{tls_port}\"\nca_file = \"{}/{ca_file}\"\n\
                 client_cert = \"{}/client.pem\"\nclient_key = {{ file = \"{}/client.key\" }}\n",
                d.display(),
                d.display(),
                d.display(),
                d.display()
            ),
        )
        .unwrap();
        let mut child = common::json_daemon(&cfg).spawn().unwrap();
        let lines = stderr_lines(&mut child);
        (Daemon(child), lines)
    };
    // The broker's CA: connected, and the device's own ACL applies to the
    // name in its certificate.
    let (daemon, lines) = run("ca.pem", "good");
    let mut seen = Vec::new();
    wait_for(&lines, "connected to the MQTT broker", &mut seen);
    ha.wait_json("nuni/room_12/nuni/state", |s| s["state"] == "idle");
    drop(daemon);
    // Another CA: the broker is not trusted, nothing is sent, and the
    // daemon says why and keeps watching.
    let (_daemon, lines) = run("other-ca.pem", "bad");
    let line = wait_for(&lines, "MQTT broker unreachable", &mut seen);
    assert!(line.to_lowercase().contains("certificate"), "{line}");
}
