//! The bridge's link runs inside the plant loop's allocation window: after the first
//! message, sending and receiving must not touch the heap.

use std::net::SocketAddr;
use std::time::Duration;

use bus::AllocationWindow;
use mavlink_bridge::ned::to_ned;
use mavlink_bridge::wire::{actuator_controls, odometry, Link};

#[global_allocator]
static ALLOCATOR: bus::CountingAllocator = bus::CountingAllocator;

#[test]
fn a_round_trip_allocates_nothing_after_the_first() {
    let any = SocketAddr::from(([127, 0, 0, 1], 0));
    let mut vehicle = Link::new(any, None, 1).expect("bind");
    let mut bridge = Link::new(any, Some(vehicle.local_addr().expect("addr")), 255).expect("bind");
    let state = to_ned(&[0.0; 12]);
    let trip = |t: u64, bridge: &mut Link, vehicle: &mut Link| {
        bridge
            .send(&actuator_controls(t, &[0.4; 4], true))
            .expect("send");
        vehicle
            .receive(Some(Duration::from_secs(5)))
            .expect("receive")
            .expect("controls");
        vehicle.send(&odometry(t, &state)).expect("answer");
        bridge
            .receive(Some(Duration::from_secs(5)))
            .expect("receive")
            .expect("odometry");
    };
    trip(0, &mut bridge, &mut vehicle);
    let window = AllocationWindow::open();
    for t in 1..=100 {
        trip(t, &mut bridge, &mut vehicle);
    }
    let allocations = window.close().expect("counted by the counting allocator");
    assert_eq!(allocations, 0, "allocations in 100 round trips");
}
