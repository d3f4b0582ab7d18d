//! Controllers on the circuits of thesis §4.2: one that drives the flow-control valves of
//! Fig. 4.1 (`vl`, alone or in a composite) is refused on a circuit that lacks them, with an
//! error naming the circuit; the pump-only laws, `vl-pump` (Eq. 4.21) among them, build on all.

use serde_json::json;
use valveless_controllers::{ControllerError, controller_names, make};
use valveless_env::config;
use valveless_env::params::{Choice, CircuitKind};

#[test]
fn vl_is_refused_on_circuits_without_flow_control_valves_and_the_rest_build() {
    for &circuit in CircuitKind::VALUES {
        let mut prior = config::preset("testbed").unwrap();
        prior.valves.circuit = circuit;
        for spec in ["vl", "hybrid+vl", "adaptive+vl", "p+vl"] {
            let built = make(spec, &prior, &json!({}));
            if circuit.has_flow_control_valves() {
                assert!(built.is_ok(), "{spec} on {circuit:?}");
                continue;
            }
            let Err(error) = built else {
                panic!("{spec} built on {circuit:?}");
            };
            assert!(
                matches!(&error, ControllerError::UnsupportedCircuit { controller, .. } if controller == "vl"),
                "{error:?}"
            );
            let message = error.to_string();
            for part in ["`vl`", &format!("`{}`", circuit.name()), "flow-control valves"] {
                assert!(message.contains(part), "{spec} on {circuit:?}: {message}");
            }
        }
        for name in controller_names().iter().filter(|n| **n != "vl") {
            assert!(make(name, &prior, &json!({})).is_ok(), "{name} on {circuit:?}");
        }
    }
}
