//! The controller proxy across two Zenoh sessions on localhost.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
use super::*;
use crate::route::Ctx;
use crate::{Side, zenoh_config};
use maglev_types::{ActuatorCommand, Cone, SensorFrame};
use std::time::{Duration, Instant};

fn session(listen: Option<&str>, connect: Option<&str>) -> zenoh::Session {
    let c = crate::BridgeConfig {
        listen: listen.map(|e| vec![e.to_string()]).unwrap_or_default(),
        connect: connect.map(|e| vec![e.to_string()]).unwrap_or_default(),
        ..crate::BridgeConfig::default()
    };
    zenoh::open(zenoh_config(&c, "t").unwrap()).wait().unwrap()
}

fn until(what: &str, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < Duration::from_secs(10), "never: {what}");
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// A controller in namespace B, behind the remote side, is announced to
/// namespace A's handshake stream as the plant-side bridge (its publisher, its
/// pid); its commands arrive from that publisher; a command put on the key by
/// anyone else is dropped; when the controller's command publisher goes, the
/// plant side's goes too; a successor is bound again.
#[test]
#[allow(clippy::too_many_lines)] // one scenario, in order: bind, forward, lose, bind again
fn the_binding_and_the_liveness_cross_and_foreign_commands_do_not() {
    maglev_runtime::ipc::quiet_iceoryx();
    let pid = std::process::id();
    let (ns_a, ns_b) = (format!("proxy-a-{pid}"), format!("proxy-b-{pid}"));
    let ep = format!("tcp/127.0.0.1:{}", 40_000 + pid % 20_000);
    let base = format!("maglev-proxy-test-{pid}");
    let node = ipc::node("proxy-test").unwrap();
    // Namespace A as the plant makes it.
    let hello_a = ipc::create_stream::<Handshake>(&node, &ns_a, Stream::Handshake).unwrap();
    let hello_a_sub = ipc::subscriber(&hello_a, &ns_a, Stream::Handshake).unwrap();
    let sensor_a = ipc::create_stream::<SensorFrame>(&node, &ns_a, Stream::Sensor).unwrap();
    let _sensor_pub = ipc::publisher(&sensor_a, &ns_a, Stream::Sensor, "test").unwrap();
    let cmd_a = ipc::create_stream::<ActuatorCommand>(&node, &ns_a, Stream::Command).unwrap();
    let cmd_a_sub = ipc::subscriber(&cmd_a, &ns_a, Stream::Command).unwrap();
    let _ev_a = ipc::create_stream::<Event>(&node, &ns_a, Stream::Events).unwrap();
    let (za, zb) = (session(Some(&ep), None), session(None, Some(&ep)));
    let never = || false;
    let cx = |session, ns, side| Ctx {
        node: &node,
        session,
        ns,
        base: base.clone(),
        queue: 64,
        side,
        deadline_ns: maglev_runtime::now_ns() + 2_000_000_000,
        stop: &never,
        waker: std::thread::current(),
        bound: Default::default(),
    };
    let mut plant_side: Vec<Box<dyn Forward>> = vec![
        Box::new(RemoteController::<Cone>::new(&cx(&za, &ns_a, Side::Plant)).unwrap()),
        Box::new(PlantPresence::<Cone>::new(&cx(&za, &ns_a, Side::Plant)).unwrap()),
    ];
    let remote_cx = cx(&zb, &ns_b, Side::Remote);
    let mut watch = PlantWatch::new(&remote_cx).unwrap();
    let mut remote: Vec<Box<dyn Forward>> =
        vec![Box::new(LocalController::<Cone>::new(&remote_cx).unwrap())];
    let poll = |plant_side: &mut Vec<Box<dyn Forward>>, remote: &mut Vec<Box<dyn Forward>>| {
        let now = maglev_runtime::now_ns();
        for r in plant_side.iter_mut().chain(remote.iter_mut()) {
            r.poll(now).unwrap();
        }
    };
    // The remote side sees the plant (this process publishes its sensor frames).
    until("the plant's token", || {
        poll(&mut plant_side, &mut remote);
        watch.poll(0).unwrap();
        watch.wait_seen(0, &never)
    });
    // A controller in B announces itself.
    let hello_b =
        ipc::open_existing::<Handshake>(&node, &ns_b, Stream::Handshake, 0, &never).unwrap();
    let hello_b_pub = ipc::publisher(&hello_b, &ns_b, Stream::Handshake, "test").unwrap();
    let cmd_b =
        ipc::open_existing::<ActuatorCommand>(&node, &ns_b, Stream::Command, 0, &never).unwrap();
    let announce = |p: &ipc::Pub<ActuatorCommand>| {
        let h = Handshake::for_machine(&Cone::DESC, 1, "test", 7, ipc::publisher_id(p));
        ipc::send(&hello_b_pub, h).unwrap();
        h
    };
    let ctl = ipc::publisher(&cmd_b, &ns_b, Stream::Command, "test").unwrap();
    let h = announce(&ctl);
    let mut seen: Option<Handshake> = None;
    until("the announcement in A", || {
        poll(&mut plant_side, &mut remote);
        if let Some(x) = ipc::receive(&hello_a_sub).unwrap() {
            seen = Some(x);
        }
        seen.is_some()
    });
    let a = seen.unwrap();
    assert_eq!(a.nonce, 7);
    assert_eq!(a.pid, pid, "the bridge's pid (this process)");
    assert_ne!(a.publisher_id(), h.publisher_id(), "rewritten");
    assert!(
        ipc::has_publisher(&cmd_a, a.publisher_id()),
        "the bridge's publisher is on A's command stream"
    );
    // Its commands arrive in A from the bridge's publisher; a foreign put does not.
    ipc::send(
        &ctl,
        ActuatorCommand {
            tick: 41,
            ..ActuatorCommand::default()
        },
    )
    .unwrap();
    let foreign = tag::<ActuatorCommand>() + ";0000000000000000000000000000beef";
    let mut buf = Vec::new();
    ActuatorCommand {
        tick: 99,
        ..ActuatorCommand::default()
    }
    .write_cdr(&mut buf);
    za.put(format!("{base}/command"), buf)
        .attachment(foreign)
        .wait()
        .unwrap();
    ipc::send(
        &ctl,
        ActuatorCommand {
            tick: 42,
            ..ActuatorCommand::default()
        },
    )
    .unwrap();
    let mut got = Vec::new();
    until("two commands in A", || {
        poll(&mut plant_side, &mut remote);
        while let Some((c, origin)) = ipc::receive_with_origin(&cmd_a_sub).unwrap() {
            assert_eq!(origin, a.publisher_id());
            got.push(c.tick);
        }
        got.len() >= 2
    });
    std::thread::sleep(Duration::from_millis(50));
    poll(&mut plant_side, &mut remote);
    assert!(
        ipc::receive(&cmd_a_sub).unwrap().is_none(),
        "nothing else came"
    );
    assert_eq!(got, [41, 42]);
    let counts = plant_side[0].report();
    assert_eq!(counts[1].1.foreign, 1, "{counts:?}");
    assert_eq!(counts[1].1.forwarded, 2, "{counts:?}");
    // The controller's publisher goes: so does the bridge's in A.
    drop(ctl);
    until("the stand-in withdrawn", || {
        poll(&mut plant_side, &mut remote);
        !ipc::has_publisher(&cmd_a, a.publisher_id())
    });
    // A successor is bound again, with a new publisher in A.
    let ctl2 = ipc::publisher(&cmd_b, &ns_b, Stream::Command, "test").unwrap();
    announce(&ctl2);
    let mut again: Option<Handshake> = None;
    until("the successor's announcement in A", || {
        poll(&mut plant_side, &mut remote);
        if let Some(x) = ipc::receive(&hello_a_sub).unwrap() {
            again = Some(x);
        }
        again.is_some()
    });
    let b = again.unwrap();
    assert_ne!(b.publisher_id(), a.publisher_id());
    assert!(ipc::has_publisher(&cmd_a, b.publisher_id()));
    // A successor that announces itself at once, before the remote side's
    // check has seen its predecessor go: bound all the same.
    drop(ctl2);
    let ctl3 = ipc::publisher(&cmd_b, &ns_b, Stream::Command, "test").unwrap();
    announce(&ctl3);
    let mut third: Option<Handshake> = None;
    until("the immediate successor's announcement in A", || {
        poll(&mut plant_side, &mut remote);
        while let Some(x) = ipc::receive(&hello_a_sub).unwrap() {
            third = Some(x);
        }
        third.is_some_and(|t| t.publisher_id() != b.publisher_id())
    });
    assert!(ipc::has_publisher(&cmd_a, third.unwrap().publisher_id()));
    assert!(!ipc::has_publisher(&cmd_a, b.publisher_id()));
}

#[test]
fn the_origin_is_the_hex_after_the_tag() {
    assert_eq!(
        parse_origin(b";000000000000000000000000000000ff"),
        Some(255)
    );
    assert_eq!(parse_origin(b""), None);
    assert_eq!(parse_origin(b";xyz"), None);
}
