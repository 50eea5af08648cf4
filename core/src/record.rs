//! One row of a run's record: what `trajectory.csv` holds and what the figures draw
//! (the supervisor records it, the `figures` crate draws it).
//!
//! Rows are written once per control cycle into a buffer allocated before the run,
//! so recording never allocates on the loop's path.

/// The vehicle's truth, the observer's estimate and the reference at one sample time.
///
/// Angles are radians in the paper's order: `theta` (pitch), `phi` (roll), `psi` (yaw).
/// The estimate and the reference carry pitch and roll only: they come out of the
/// flatness map, which assumes zero yaw.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct TrajectoryRow {
    /// Physical sample time, s.
    pub t: f64,
    /// True position `[x, y, z]`, m.
    pub position: [f64; 3],
    /// True velocity, m/s.
    pub velocity: [f64; 3],
    /// True attitude `[theta, phi, psi]`, rad.
    pub attitude: [f64; 3],
    /// True attitude rates `[theta_dot, phi_dot, psi_dot]`, rad/s.
    pub attitude_rate: [f64; 3],
    /// Reference position, m.
    pub position_ref: [f64; 3],
    /// Reference velocity, m/s.
    pub velocity_ref: [f64; 3],
    /// Reference attitude `[theta, phi]` from the flatness map of the reference, rad.
    pub attitude_ref: [f64; 2],
    /// Reference attitude rates `[theta_dot, phi_dot]`, rad/s.
    pub attitude_rate_ref: [f64; 2],
    /// Estimated position (observer chain component 1), m.
    pub position_hat: [f64; 3],
    /// Estimated velocity (chain component 2), m/s.
    pub velocity_hat: [f64; 3],
    /// Attitude `[theta, phi]` from the flatness map of the estimate, rad.
    pub attitude_hat: [f64; 2],
    /// Attitude rates `[theta_dot, phi_dot]` from the flatness map of the estimate, rad/s.
    pub attitude_rate_hat: [f64; 2],
    /// Inputs applied over the following period `[tau1, tau2, tau3, tau4]` (N, N, N, N m).
    pub inputs: [f64; 4],
}

/// One field of [`TrajectoryRow`] as the files show it: its name (the serde name,
/// which `run.mcap`'s and the live view's cycle messages carry) and the names of its
/// columns in `trajectory.csv`.
#[derive(Debug, Clone, Copy)]
pub struct RowField {
    pub name: &'static str,
    pub columns: &'static [&'static str],
    pub values: fn(&TrajectoryRow) -> &[f64],
}

impl TrajectoryRow {
    /// Every field, in `trajectory.csv`'s column order: the one list that a new field
    /// is added to (the test below fails until it is).
    pub const FIELDS: [RowField; 14] = [
        RowField {
            name: "t",
            columns: &["t"],
            values: |r| std::slice::from_ref(&r.t),
        },
        RowField {
            name: "position",
            columns: &["x", "y", "z"],
            values: |r| &r.position,
        },
        RowField {
            name: "velocity",
            columns: &["vx", "vy", "vz"],
            values: |r| &r.velocity,
        },
        RowField {
            name: "attitude",
            columns: &["theta", "phi", "psi"],
            values: |r| &r.attitude,
        },
        RowField {
            name: "attitude_rate",
            columns: &["theta_dot", "phi_dot", "psi_dot"],
            values: |r| &r.attitude_rate,
        },
        RowField {
            name: "position_ref",
            columns: &["x_ref", "y_ref", "z_ref"],
            values: |r| &r.position_ref,
        },
        RowField {
            name: "velocity_ref",
            columns: &["vx_ref", "vy_ref", "vz_ref"],
            values: |r| &r.velocity_ref,
        },
        RowField {
            name: "position_hat",
            columns: &["x_hat", "y_hat", "z_hat"],
            values: |r| &r.position_hat,
        },
        RowField {
            name: "velocity_hat",
            columns: &["vx_hat", "vy_hat", "vz_hat"],
            values: |r| &r.velocity_hat,
        },
        RowField {
            name: "inputs",
            columns: &["tau1", "tau2", "tau3", "tau4"],
            values: |r| &r.inputs,
        },
        RowField {
            name: "attitude_ref",
            columns: &["theta_ref", "phi_ref"],
            values: |r| &r.attitude_ref,
        },
        RowField {
            name: "attitude_rate_ref",
            columns: &["theta_dot_ref", "phi_dot_ref"],
            values: |r| &r.attitude_rate_ref,
        },
        RowField {
            name: "attitude_hat",
            columns: &["theta_hat", "phi_hat"],
            values: |r| &r.attitude_hat,
        },
        RowField {
            name: "attitude_rate_hat",
            columns: &["theta_dot_hat", "phi_dot_hat"],
            values: |r| &r.attitude_rate_hat,
        },
    ];

    /// `trajectory.csv`'s header line (without its newline).
    pub fn csv_header() -> String {
        Self::FIELDS
            .iter()
            .flat_map(|f| f.columns.iter().copied())
            .collect::<Vec<_>>()
            .join(",")
    }

    /// The row's values in `trajectory.csv`'s column order.
    pub fn csv_values(&self) -> impl Iterator<Item = f64> + '_ {
        Self::FIELDS
            .iter()
            .flat_map(move |f| (f.values)(self).iter().copied())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A row whose every value is distinct, so that a field read twice or in the wrong
    /// place shows.
    fn numbered_row() -> TrajectoryRow {
        let mut k = 0.0;
        let mut next = || {
            k += 1.0;
            k
        };
        let mut take = |n: usize| -> Vec<f64> { (0..n).map(|_| next()).collect() };
        let a3 = |v: Vec<f64>| [v[0], v[1], v[2]];
        let a2 = |v: Vec<f64>| [v[0], v[1]];
        TrajectoryRow {
            t: take(1)[0],
            position: a3(take(3)),
            velocity: a3(take(3)),
            attitude: a3(take(3)),
            attitude_rate: a3(take(3)),
            position_ref: a3(take(3)),
            velocity_ref: a3(take(3)),
            attitude_ref: a2(take(2)),
            attitude_rate_ref: a2(take(2)),
            position_hat: a3(take(3)),
            velocity_hat: a3(take(3)),
            attitude_hat: a2(take(2)),
            attitude_rate_hat: a2(take(2)),
            inputs: {
                let v = take(4);
                [v[0], v[1], v[2], v[3]]
            },
        }
    }

    /// The list names every serialized field once, with as many columns as the
    /// field has values and the field's own values: adding a field to the row without
    /// adding it to the list fails here.
    #[test]
    fn the_field_list_is_the_row_field_for_field() {
        let row = numbered_row();
        let json = serde_json::to_value(row).expect("json");
        let object = json.as_object().expect("an object");
        assert_eq!(object.len(), TrajectoryRow::FIELDS.len(), "{object:?}");
        for field in TrajectoryRow::FIELDS {
            let serialized: Vec<f64> = match &object[field.name] {
                serde_json::Value::Array(items) => {
                    items.iter().filter_map(serde_json::Value::as_f64).collect()
                }
                value => value.as_f64().into_iter().collect(),
            };
            assert_eq!(
                (field.values)(&row),
                serialized.as_slice(),
                "{}",
                field.name
            );
            assert_eq!(field.columns.len(), serialized.len(), "{}", field.name);
        }
        let values: Vec<f64> = row.csv_values().collect();
        let mut sorted = values.clone();
        sorted.sort_by(f64::total_cmp);
        sorted.dedup();
        assert_eq!(sorted.len(), values.len(), "every value once");
    }

    /// The header `trajectory.csv` has always had (docs/outputs.md, the Python
    /// package and the tests read its columns by name).
    #[test]
    fn the_csv_header_keeps_its_columns() {
        assert_eq!(
            TrajectoryRow::csv_header(),
            "t,x,y,z,vx,vy,vz,theta,phi,psi,theta_dot,phi_dot,psi_dot,\
             x_ref,y_ref,z_ref,vx_ref,vy_ref,vz_ref,x_hat,y_hat,z_hat,vx_hat,vy_hat,vz_hat,\
             tau1,tau2,tau3,tau4,theta_ref,phi_ref,theta_dot_ref,phi_dot_ref,\
             theta_hat,phi_hat,theta_dot_hat,phi_dot_hat"
        );
        assert_eq!(TrajectoryRow::default().csv_values().count(), 37);
    }
}
