//! The interactive view's handlers, on the simulation: a left-drag push adds momentum in
//! the drag direction; a right-drag tilt changes the scene's gravity (and the flow).

mod common;

use wavetank::{Method, Simulation};

fn momentum(sim: &Simulation) -> [f64; 2] {
    let st = sim.state();
    let p = &st.particles;
    let mut m = [0.0f64; 2];
    if !p.has_velocity() {
        return m; // sl markers carry no velocity
    }
    for k in 0..p.len() {
        m[0] += p.vx[k] as f64;
        m[1] += p.vy[k] as f64;
    }
    m
}

fn grid_momentum_x(sim: &Simulation) -> f64 {
    sim.state().vel.u.data.iter().map(|&u| u as f64).sum()
}

#[test]
fn a_drag_adds_momentum_in_the_drag_direction() {
    // dam-break: a column of liquid free to move sideways (in a tank filled from wall to
    // wall, incompressibility would turn a sideways push into circulation)
    let scene = common::scene("dam-break", Some(32));
    for method in [Method::Flip, Method::Apic, Method::Pic, Method::Sl] {
        let mut sim = Simulation::new(&scene, common::config(&scene, method, 4)).unwrap();
        sim.step_frame();
        let g = sim.grid();
        // the middle of the liquid
        let st = sim.state();
        let n = st.particles.len() as f32;
        let at = [
            st.particles.x.iter().sum::<f32>() / n,
            st.particles.y.iter().sum::<f32>() / n,
        ];
        let before = momentum(&sim);
        let u_before = grid_momentum_x(&sim);
        sim.push(at, [2.0, 0.0], 6.0 * g.dx);
        let after = momentum(&sim);
        assert!(
            grid_momentum_x(&sim) > u_before + 1.0,
            "{method}: the grid's x momentum did not grow"
        );
        if method != Method::Sl {
            assert!(
                after[0] > before[0] + 10.0,
                "{method}: particle x momentum {:.3} -> {:.3}",
                before[0],
                after[0]
            );
            assert!(
                (after[1] - before[1]).abs() < 1e-3,
                "{method}: a horizontal push changed y momentum"
            );
        }
        // and the liquid keeps moving that way after a frame
        let mut calm = Simulation::new(&scene, common::config(&scene, method, 4)).unwrap();
        calm.step_frame();
        calm.step_frame();
        sim.step_frame();
        let (pushed, still) = if method == Method::Sl {
            (grid_momentum_x(&sim), grid_momentum_x(&calm))
        } else {
            (momentum(&sim)[0], momentum(&calm)[0])
        };
        assert!(
            pushed > still + 0.5,
            "{method}: the push did not carry into the next frame ({still:.3} -> {pushed:.3})"
        );
    }
}

#[test]
fn a_push_outside_the_liquid_or_with_bad_input_changes_no_particle() {
    let scene = common::scene("still", Some(32));
    let mut sim = Simulation::new(&scene, common::config(&scene, Method::Flip, 4)).unwrap();
    let before = sim.state();
    let g = sim.grid();
    sim.push([0.5 * g.width(), 0.95 * g.height()], [3.0, 0.0], 2.0 * g.dx);
    sim.push([0.5, 0.5], [f32::NAN, 0.0], 0.1);
    sim.push([0.5, 0.5], [1.0, 0.0], -1.0);
    assert_eq!(sim.state().particles, before.particles);
}

#[test]
fn a_tilt_changes_the_scenes_gravity_and_the_flow() {
    let scene = common::scene("still", Some(32));
    let mut sim = Simulation::new(&scene, common::config(&scene, Method::Flip, 4)).unwrap();
    assert_eq!(sim.scene().physics.gravity, [0.0, -9.81]);
    sim.set_gravity([6.0, -7.0]);
    assert_eq!(sim.scene().physics.gravity, [6.0, -7.0]);
    sim.set_gravity([f64::NAN, 0.0]);
    assert_eq!(sim.scene().physics.gravity, [6.0, -7.0], "NaN is ignored");
    for _ in 0..3 {
        sim.step_frame();
    }
    assert!(
        momentum(&sim)[0] > 1.0,
        "gravity tilted to +x should move the liquid to +x"
    );
}
