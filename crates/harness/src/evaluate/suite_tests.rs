//! Tests of [`super`]: the suites, their cases and sweeps, and the refusals.

use super::*;

fn parse(text: &str) -> Result<Suite> {
    Suite::parse(text, Path::new("test-suite.toml"))
}

#[test]
fn the_default_suite_loads_with_an_id_per_case() -> Result<()> {
    let s = Suite::resolve("cone")?;
    let ids: Vec<&str> = s.cases.iter().map(|c| c.id.as_str()).collect();
    assert!(ids.contains(&"step-position"), "{ids:?}");
    assert!(ids.contains(&"gyro-compensation/on-1000rpm"), "{ids:?}");
    let gyro = s
        .cases
        .iter()
        .find(|c| c.id == "gyro-compensation/on-100rpm");
    assert_eq!(
        gyro.map(|c| c.duration_s),
        Some(35.0),
        "the variant's own duration"
    );
    Ok(())
}

#[test]
fn every_builtin_suite_loads() -> Result<()> {
    let mut n = 0;
    for e in std::fs::read_dir(suite_dir())? {
        let p = e?.path();
        if p.extension().is_some_and(|x| x == "toml") {
            let s = Suite::resolve(&p.display().to_string())?;
            assert!(!s.cases.is_empty(), "{}", p.display());
            n += 1;
        }
    }
    assert!(n >= 3, "cone, mb-motor, robustness");
    let r = Suite::resolve("robustness")?;
    assert_eq!(r.cases.len(), 200);
    Ok(())
}

fn refusal(text: &str) -> String {
    parse(text)
        .err()
        .map(|e| format!("{e:#}"))
        .unwrap_or_default()
}

#[test]
fn bad_suites_are_refused_naming_the_problem() {
    let case = |body: &str| format!("name = \"x\"\n[[case]]\n{body}\n");
    let e = refusal("name = \"x\"\n");
    assert!(e.contains("no cases"), "{e}");
    let e = refusal(&case("scenario = \"no-such\""));
    assert!(e.contains("unknown scenario `no-such`"), "{e}");
    let e = refusal(&case("scenario = \"step-position\"\nspeed = 3"));
    assert!(e.contains("unknown field `speed`"), "{e}");
    let e = refusal(&case(
        "scenario = \"gyro-compensation\"\nvariant = \"on-5rpm\"",
    ));
    assert!(
        e.contains("no variant `on-5rpm`") && e.contains("on-1000rpm"),
        "{e}"
    );
    let e = refusal(&format!(
        "{}[[case]]\nscenario = \"step-position\"\n",
        case("scenario = \"step-position\"")
    ));
    assert!(e.contains("two cases named `step-position`"), "{e}");
}

#[test]
fn a_case_sets_its_seed_and_duration_and_can_be_selected() -> Result<()> {
    let s = parse(
        "name = \"x\"\n[[case]]\nscenario = \"step-position\"\nseed = 7\nduration_s = \"100ms\"\n[[case]]\nscenario = \"step-orientation\"\n",
    )?;
    assert_eq!((s.cases[0].seed, s.cases[0].ticks()), (7, 1000));
    let one = s.clone().select(&["step-orientation".into()])?;
    assert_eq!(one.cases.len(), 1);
    let e = s
        .select(&["nope".into()])
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(
        e.contains("no case `nope`") && e.contains("step-position"),
        "{e}"
    );
    Ok(())
}

#[test]
fn a_grid_sweep_makes_every_combination_with_its_values_applied() -> Result<()> {
    let s = parse(
        "name = \"x\"\n[[sweep]]\nname = \"dist\"\nscenario = \"dynamic-environment\"\nduration_s = 0.1\n\
         [sweep.vary]\nseed = [1, 2]\n\"plant.disturbance.force_amplitude_n\" = { min = 40.0, max = 120.0, steps = 3 }\n",
    )?;
    assert_eq!(s.cases.len(), 6);
    assert_eq!(s.cases[0].id, "dist/0001");
    let last = &s.cases[5];
    assert_eq!(last.seed, 2);
    let CaseKind::Cone { run, .. } = &last.kind else {
        panic!("a cone case")
    };
    assert_eq!(run.plant.disturbance.force_amplitude_n, 120.0);
    assert_eq!(
        last.params.get("plant.disturbance.force_amplitude_n"),
        Some(&120.0)
    );
    assert!(
        last.text.contains("force_amplitude_n = 120.0"),
        "{}",
        last.text
    );
    // The torque is the scenario's: only the swept key changes.
    assert_eq!(run.plant.disturbance.torque_amplitude_nm, 41.0);
    assert_eq!(s.clone().select(&["dist".into()])?.cases.len(), 6);
    Ok(())
}

#[test]
fn random_draws_are_seeded_and_bad_sweeps_are_refused() -> Result<()> {
    let text = "name = \"x\"\n[[sweep]]\nname = \"m\"\nscenario = \"step-position\"\ndraws = 5\ndraw_seed = 3\n\
                [sweep.vary]\n\"plant.mismatch.scale\" = { min = 0.9, max = 1.1 }\n";
    let a = parse(text)?;
    let b = parse(&text.replace("\"plant.mismatch.scale\"", "plant.mismatch.scale"))?;
    let scale = |c: &Case| match &c.kind {
        CaseKind::Cone { run, .. } => run.plant.mismatch.scale,
        CaseKind::Mb { .. } => f64::NAN,
    };
    let scales = |s: &Suite| s.cases.iter().map(scale).collect::<Vec<_>>();
    assert_eq!(
        scales(&a),
        scales(&b),
        "the same draws for the same draw_seed, dotted or quoted"
    );
    assert_eq!(b.sweeps[0].1, vec!["plant.mismatch.scale".to_string()]);
    assert!(
        scales(&a).iter().all(|v| (0.9..=1.1).contains(v)),
        "{:?}",
        scales(&a)
    );
    let sweep = |vary: &str| {
        format!(
            "name = \"x\"\n[[sweep]]\nname = \"m\"\nscenario = \"step-position\"\n[sweep.vary]\n{vary}\n"
        )
    };
    for (vary, what) in [
        ("seed = []", "has no values"),
        (
            "\"plant.mismatch.scale\" = { min = 1.0, max = 2.0, steps = 0 }",
            "steps = 0",
        ),
        (
            "\"plant.mismatch.scale\" = { min = 1.0, max = 2.0 }",
            "needs `steps`",
        ),
        (
            "\"controller.rate_hz\" = [1.0]",
            "only `seed` and `plant.` keys",
        ),
        ("\"plant.mismatch.scael\" = [1.0]", "scael"),
        ("\"plant.mismatch.scale\" = [1000.0]", "mismatch.scale"),
    ] {
        let e = refusal(&sweep(vary));
        assert!(e.contains(what), "{vary}: {e}");
    }
    Ok(())
}
