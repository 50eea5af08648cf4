//! The two MAVLink messages of the bridge and the emulator, and the link that carries
//! them: `HIL_ACTUATOR_CONTROLS` (the bridge's four normalised rotor outputs, taking
//! effect at `time_usec`) and `ODOMETRY` (the vehicle's state at `time_usec`: position
//! and attitude in `MAV_FRAME_LOCAL_NED`, velocity and rates in `MAV_FRAME_BODY_FRD`,
//! as PX4 sends it).
//!
//! Lockstep as PX4's simulator interface has it: the vehicle's time is the time the
//! actuator messages carry. Every `HIL_ACTUATOR_CONTROLS` makes the vehicle integrate
//! up to its `time_usec` under the outputs it held, hold the new ones, and answer with
//! one `ODOMETRY` of that `time_usec`, so the bridge knows which answer is which.

use std::io::{self, Read};
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

use mavlink::dialects::common::{
    HilActuatorControlsFlags, MavFrame, MavMessage, MavModeFlag, HIL_ACTUATOR_CONTROLS_DATA,
    ODOMETRY_DATA,
};
use mavlink::error::MessageReadError;
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::ned::NedState;

/// A message the bridge or the emulator cannot use: what is wrong with it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    #[error("ODOMETRY.{field} = {value}: expected {accepted}")]
    Odometry {
        field: &'static str,
        value: String,
        accepted: &'static str,
    },
    #[error("HIL_ACTUATOR_CONTROLS.{field} = {value}: expected {accepted}")]
    ActuatorControls {
        field: &'static str,
        value: String,
        accepted: &'static str,
    },
}

/// The rotor outputs that take effect at `time_usec`.
pub fn actuator_controls(time_usec: u64, outputs: &[f32; 4], lockstep: bool) -> MavMessage {
    let mut controls = [0.0; 16];
    controls[..4].copy_from_slice(outputs);
    MavMessage::HIL_ACTUATOR_CONTROLS(HIL_ACTUATOR_CONTROLS_DATA {
        time_usec,
        flags: if lockstep {
            HilActuatorControlsFlags::HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
        } else {
            HilActuatorControlsFlags::empty()
        },
        controls,
        mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED | MavModeFlag::MAV_MODE_FLAG_HIL_ENABLED,
    })
}

/// The four rotor outputs of an actuator message; the twelve other channels must be 0
/// (a "+" quadrotor drives four).
pub fn rotor_outputs(m: &HIL_ACTUATOR_CONTROLS_DATA) -> Result<[f32; 4], WireError> {
    if let Some(i) = m.controls[4..].iter().position(|&c| c != 0.0) {
        return Err(WireError::ActuatorControls {
            field: "controls",
            value: format!("{} at channel {}", m.controls[4 + i], 4 + i),
            accepted: "0 on channels 4..16 (four rotors)",
        });
    }
    let mut outputs = [0.0; 4];
    outputs.copy_from_slice(&m.controls[..4]);
    Ok(outputs)
}

fn rotation(q: &[f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
}

/// The vehicle's state at `time_usec` as an `ODOMETRY` message.
pub fn odometry(time_usec: u64, s: &NedState) -> MavMessage {
    let v_frd = rotation(&s.attitude_q).inverse_transform_vector(&Vector3::from(s.velocity_ned));
    let f = |x: f64| x as f32;
    MavMessage::ODOMETRY(ODOMETRY_DATA {
        time_usec,
        x: f(s.position_ned[0]),
        y: f(s.position_ned[1]),
        z: f(s.position_ned[2]),
        q: s.attitude_q.map(f),
        vx: f(v_frd.x),
        vy: f(v_frd.y),
        vz: f(v_frd.z),
        rollspeed: f(s.rates_frd[0]),
        pitchspeed: f(s.rates_frd[1]),
        yawspeed: f(s.rates_frd[2]),
        // The first entry NaN: no covariance known (the message's convention).
        pose_covariance: nan_first(),
        velocity_covariance: nan_first(),
        frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
        child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
    })
}

fn nan_first() -> [f32; 21] {
    let mut c = [0.0; 21];
    c[0] = f32::NAN;
    c
}

/// The state an `ODOMETRY` message carries, refused unless its frames are the ones
/// [`odometry`] writes and every number is finite.
pub fn state_of(m: &ODOMETRY_DATA) -> Result<NedState, WireError> {
    if m.frame_id != MavFrame::MAV_FRAME_LOCAL_NED {
        return Err(WireError::Odometry {
            field: "frame_id",
            value: format!("{:?}", m.frame_id),
            accepted: "MAV_FRAME_LOCAL_NED",
        });
    }
    if m.child_frame_id != MavFrame::MAV_FRAME_BODY_FRD {
        return Err(WireError::Odometry {
            field: "child_frame_id",
            value: format!("{:?}", m.child_frame_id),
            accepted: "MAV_FRAME_BODY_FRD",
        });
    }
    let numbers = [
        ("x", m.x),
        ("y", m.y),
        ("z", m.z),
        ("q[0]", m.q[0]),
        ("q[1]", m.q[1]),
        ("q[2]", m.q[2]),
        ("q[3]", m.q[3]),
        ("vx", m.vx),
        ("vy", m.vy),
        ("vz", m.vz),
        ("rollspeed", m.rollspeed),
        ("pitchspeed", m.pitchspeed),
        ("yawspeed", m.yawspeed),
    ];
    if let Some((field, value)) = numbers.iter().find(|(_, v)| !v.is_finite()) {
        return Err(WireError::Odometry {
            field,
            value: value.to_string(),
            accepted: "a finite number",
        });
    }
    let q = m.q.map(f64::from);
    let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
    // float32 components of a unit quaternion: norm 1 to about 1e-7.
    if !((norm - 1.0).abs() < 1e-3) {
        return Err(WireError::Odometry {
            field: "q",
            value: format!("{q:?} (norm {norm})"),
            accepted: "a unit quaternion [w, x, y, z]",
        });
    }
    let attitude = rotation(&q);
    let v_frd = Vector3::new(f64::from(m.vx), f64::from(m.vy), f64::from(m.vz));
    let v_ned = attitude.transform_vector(&v_frd);
    Ok(NedState {
        position_ned: [f64::from(m.x), f64::from(m.y), f64::from(m.z)],
        velocity_ned: [v_ned.x, v_ned.y, v_ned.z],
        attitude_q: [attitude.w, attitude.i, attitude.j, attitude.k],
        rates_frd: [
            f64::from(m.rollspeed),
            f64::from(m.pitchspeed),
            f64::from(m.yawspeed),
        ],
    })
}

/// A UDP socket read one datagram at a time: MAVLink over UDP puts whole frames in
/// each datagram. Remembers who sent the last one (the emulator answers it).
struct Datagrams {
    socket: UdpSocket,
    last_sender: Option<SocketAddr>,
}

impl Read for Datagrams {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let (n, from) = self.socket.recv_from(buf)?;
        self.last_sender = Some(from);
        Ok(n)
    }
}

/// One end of a MAVLink-over-UDP link: v2 frames, one per datagram, read and written
/// without allocating after the first message (the bridge runs inside the loop's
/// allocation window).
pub struct Link {
    reader: MavlinkReader<Datagrams>,
    header: MavHeader,
    out: Vec<u8>,
    /// Where [`Link::send`] goes: the peer given, or the last sender heard.
    peer: Option<SocketAddr>,
}

impl Link {
    /// A link bound to `local`, sending to `peer` (`None`: to whoever spoke last), as
    /// MAVLink system `system_id`.
    pub fn new(local: SocketAddr, peer: Option<SocketAddr>, system_id: u8) -> io::Result<Self> {
        let socket = UdpSocket::bind(local)?;
        Ok(Self {
            reader: MavlinkReader::new(Datagrams {
                socket,
                last_sender: None,
            }),
            header: MavHeader {
                system_id: u32::from(system_id),
                component_id: 1,
                sequence: 0,
            },
            out: Vec::with_capacity(mavlink::consts::MAX_FRAME_SIZE),
            peer,
        })
    }

    /// The address this end is bound to (the port the system chose for port 0).
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.reader.get_ref().socket.local_addr()
    }

    /// Sends `message` to the peer. Without one (an emulator nobody has spoken to yet)
    /// it is an error of kind `NotConnected`.
    pub fn send(&mut self, message: &MavMessage) -> io::Result<()> {
        let peer = self
            .peer
            .or(self.reader.get_ref().last_sender)
            .ok_or_else(|| io::Error::new(io::ErrorKind::NotConnected, "no peer yet"))?;
        self.out.clear();
        mavlink::write_v2_msg(&mut self.out, self.header, message).map_err(io::Error::other)?;
        self.header.sequence = self.header.sequence.wrapping_add(1);
        self.reader.get_ref().socket.send_to(&self.out, peer)?;
        Ok(())
    }

    /// The next message, waiting at most `timeout` (`None`: without limit); `None`
    /// when none came in time. A datagram that is not a valid v2 frame of the common
    /// dialect is an error, and is consumed.
    pub fn receive(&mut self, timeout: Option<Duration>) -> io::Result<Option<MavMessage>> {
        // A zero read timeout means "none" to the socket: wait the shortest it takes.
        let limit = timeout.map(|t| t.max(Duration::from_nanos(1)));
        self.reader.get_ref().socket.set_read_timeout(limit)?;
        match self.reader.read_message::<MavMessage>(MavlinkVersion::V2) {
            Ok((_, message)) => Ok(Some(message)),
            Err(MessageReadError::Io(e))
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                Ok(None)
            }
            Err(MessageReadError::Io(e)) => Err(e),
            Err(MessageReadError::Parse(e)) => Err(io::Error::new(io::ErrorKind::InvalidData, e)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ned::{from_ned, to_ned};
    use proptest::prelude::*;

    fn model_state() -> impl Strategy<Value = [f64; 12]> {
        (
            prop::array::uniform6(-5.0..5.0f64),
            prop::array::uniform3(-1.2..1.2f64),
            prop::array::uniform3(-3.0..3.0f64),
        )
            .prop_map(|(pv, att, rates)| {
                [
                    pv[0], pv[1], pv[2], pv[3], pv[4], pv[5], att[0], att[1], att[2], rates[0],
                    rates[1], rates[2],
                ]
            })
    }

    proptest! {
        #[test]
        fn odometry_carries_the_model_state_to_float32_precision(x in model_state()) {
            let MavMessage::ODOMETRY(m) = odometry(7, &to_ned(&x)) else {
                panic!("odometry builds an ODOMETRY message");
            };
            prop_assert_eq!(m.time_usec, 7);
            let back = from_ned(&state_of(&m).expect("a valid message")).expect("away from +-90 deg");
            for (i, (a, b)) in x.iter().zip(back.iter()).enumerate() {
                // float32 carries ~7 digits; the Euler rates divide by cos(theta).
                prop_assert!((a - b).abs() < 2e-5 * (1.0 + a.abs()), "component {}: {} vs {}", i, a, b);
            }
        }
    }

    #[test]
    fn velocity_travels_in_the_body_frame() {
        // Yawed 90 degrees (nose along ENU y = NED north), flying north at 1 m/s: in FRD
        // that is straight ahead.
        let mut x = [0.0; 12];
        x[8] = std::f64::consts::FRAC_PI_2;
        x[4] = 1.0;
        let MavMessage::ODOMETRY(m) = odometry(0, &to_ned(&x)) else {
            panic!("odometry builds an ODOMETRY message");
        };
        assert!(
            (m.vx - 1.0).abs() < 1e-6 && m.vy.abs() < 1e-6 && m.vz.abs() < 1e-6,
            "{m:?}"
        );
    }

    #[test]
    fn a_foreign_frame_or_a_number_that_is_not_is_refused_by_name() {
        let MavMessage::ODOMETRY(good) = odometry(0, &to_ned(&[0.0; 12])) else {
            panic!("odometry builds an ODOMETRY message");
        };
        let mut m = good.clone();
        m.frame_id = MavFrame::MAV_FRAME_LOCAL_ENU;
        let e = state_of(&m).expect_err("ENU refused").to_string();
        assert!(
            e.contains("frame_id") && e.contains("MAV_FRAME_LOCAL_NED"),
            "{e}"
        );
        let mut m = good.clone();
        m.vy = f32::NAN;
        let e = state_of(&m).expect_err("NaN refused").to_string();
        assert!(e.contains("ODOMETRY.vy = NaN"), "{e}");
        let mut m = good;
        m.q = [0.5, 0.0, 0.0, 0.0];
        let e = state_of(&m).expect_err("not unit").to_string();
        assert!(e.contains("ODOMETRY.q"), "{e}");
    }

    #[test]
    fn actuator_controls_carry_four_rotors_and_refuse_a_fifth() {
        let MavMessage::HIL_ACTUATOR_CONTROLS(mut m) =
            actuator_controls(5, &[0.1, 0.2, 0.3, 0.4], true)
        else {
            panic!("builds HIL_ACTUATOR_CONTROLS");
        };
        assert_eq!(rotor_outputs(&m), Ok([0.1, 0.2, 0.3, 0.4]));
        assert!(m
            .flags
            .contains(HilActuatorControlsFlags::HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP));
        m.controls[6] = 0.5;
        let e = rotor_outputs(&m)
            .expect_err("channel 6 refused")
            .to_string();
        assert!(e.contains("channel 6"), "{e}");
    }

    #[test]
    fn a_link_pair_carries_messages_over_loopback_and_answers_the_last_sender() {
        let any = SocketAddr::from(([127, 0, 0, 1], 0));
        let mut vehicle = Link::new(any, None, 1).expect("bind");
        let vehicle_addr = vehicle.local_addr().expect("addr");
        let mut bridge = Link::new(any, Some(vehicle_addr), 255).expect("bind");
        assert_eq!(
            vehicle
                .send(&odometry(0, &to_ned(&[0.0; 12])))
                .map_err(|e| e.kind()),
            Err(io::ErrorKind::NotConnected)
        );
        bridge
            .send(&actuator_controls(42, &[0.25; 4], false))
            .expect("send");
        let got = vehicle
            .receive(Some(Duration::from_secs(5)))
            .expect("receive");
        let Some(MavMessage::HIL_ACTUATOR_CONTROLS(m)) = got else {
            panic!("expected actuator controls, got {got:?}");
        };
        assert_eq!((m.time_usec, rotor_outputs(&m)), (42, Ok([0.25; 4])));
        vehicle
            .send(&odometry(42, &to_ned(&[0.0; 12])))
            .expect("answer");
        let got = bridge
            .receive(Some(Duration::from_secs(5)))
            .expect("receive");
        assert!(
            matches!(got, Some(MavMessage::ODOMETRY(ref o)) if o.time_usec == 42),
            "{got:?}"
        );
        assert!(bridge
            .receive(Some(Duration::from_millis(20)))
            .expect("quiet")
            .is_none());
    }
}
