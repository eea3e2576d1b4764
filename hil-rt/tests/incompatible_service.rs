//! A service created first by another process with other settings or another payload type
//! (an outside controller that started before the plant, with iceoryx2's defaults) is
//! refused with what this process needs and what the service has, not a bare iceoryx2
//! error code.

use hil_rt::ipc::{IpcError, PlantPorts, create_node};
use iceoryx2::prelude::ServiceName;
use ipc_types::{PlantState, ServiceNames, unique_run_prefix};

fn names(tag: &str) -> ServiceNames {
    ServiceNames::new(&format!("{}-{tag}", unique_run_prefix())).expect("a valid prefix")
}

fn incompatible(result: Result<PlantPorts, IpcError>) -> (String, String, String) {
    match result {
        Err(IpcError::Incompatible {
            service,
            expected,
            found,
            ..
        }) => (service, expected, found),
        Err(e) => panic!("expected an incompatible-service error, got: {e}"),
        Ok(_) => panic!("the plant opened a service it cannot use"),
    }
}

#[test]
fn a_state_service_created_with_default_settings_names_the_buffer_it_lacks() {
    let names = names("defaults");
    let outsider = create_node("outside-client").expect("node");
    // iceoryx2's defaults, as a client that creates the service first would have them.
    let _service = outsider
        .service_builder(&ServiceName::new(&names.state).expect("name"))
        .publish_subscribe::<PlantState>()
        .subscriber_max_buffer_size(2)
        .create()
        .expect("the outsider creates the state service");
    let (service, expected, found) = incompatible(PlantPorts::open(&names));
    assert_eq!(service, names.state);
    assert!(expected.contains("a subscriber buffer of 8"), "{expected}");
    assert!(found.contains("a subscriber buffer of 2"), "{found}");
    assert!(
        found.contains("amt_hil::PlantState::v3 (192 bytes, aligned to 8)"),
        "{found}"
    );
}

#[test]
fn a_state_service_of_another_payload_type_names_both_types() {
    let names = names("type");
    let outsider = create_node("outside-client").expect("node");
    let _service = outsider
        .service_builder(&ServiceName::new(&names.state).expect("name"))
        .publish_subscribe::<u64>()
        .max_publishers(1)
        .max_subscribers(4)
        .max_nodes(8)
        .subscriber_max_buffer_size(8)
        .history_size(0)
        .create()
        .expect("the outsider creates the state service");
    let (_, expected, found) = incompatible(PlantPorts::open(&names));
    assert!(
        expected.starts_with("payload amt_hil::PlantState::v3 (192 bytes, aligned to 8)"),
        "{expected}"
    );
    assert!(
        found.starts_with("payload u64 (8 bytes, aligned to 8)"),
        "{found}"
    );
    let text = IpcError::Incompatible {
        service: names.state.clone(),
        cause: "IncompatibleTypes".into(),
        expected,
        found,
    }
    .to_string();
    assert!(text.contains("docs/interface.md"), "{text}");
}
