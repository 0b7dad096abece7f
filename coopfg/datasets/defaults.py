"""Each dataset family's default sensor models: what the filters are told on a recording
when nothing is fitted on it (:mod:`coopfg.datasets.calibration` falls back to them,
:mod:`coopfg.datasets.scenario` builds the scenario with them)."""

#: The sensor models the filters are told, per dataset family, from the measurements of
#: ``experiments/calibrate_recordings.py`` (``reports/real_data/calibration.md``):
#: odometry densities [m^2/s, m^2/s, rad^2/s] measured over 5 s windows and rounded up to
#: about twice that, except MR.CLAM's forward density, taken from the 60 s windows (the
#: scale of the gaps between A2's fixes): its odometry over-reports distance by ~9%, a
#: bias that white noise fitted on short windows under-represents (measured: a2-only ANEES
#: 16 with 5e-4, 4.7 with 4e-3, on MR.CLAM 2->1), and Plaza's turn density (below); the
#: range std the filters are told and
#: the scale the recorded ranges are divided by (Plaza's UWB ranges read 7% long, with no
#: offset).
#: ``init_vel_std`` [m/s] is the velocity prior at a start (module docstring): at or above
#: the fastest speed the family's truth shows (MR.CLAM 0.09 m/s; Plaza1 1.8, Plaza2 4.7 m/s
#: at 1.9 std; the events example 0.9 m/s).
DATASET_DEFAULTS = {
    "mrclam": {
        "odom_q_forward": 4e-3,
        "odom_q_lateral": 2e-4,
        "odom_q_turn": 3e-3,
        "range_std": 0.1,
        "range_scale": 1.0,
        "init_vel_std": 0.1,
    },
    "plaza": {
        "odom_q_forward": 6e-3,
        "odom_q_lateral": 5e-3,
        # Plaza's ground-truth heading is its odometry's own (their increments agree to
        # 1e-15), so this density cannot be measured: a 0.01 rad/sqrt(s) random walk assumed
        "odom_q_turn": 1e-4,
        "range_std": 0.6,
        "range_scale": 1.07,
        "init_vel_std": 2.5,
    },
    # a recording in the events format: nothing measured on it yet, FixPlan's own defaults
    "events": {
        "odom_q_forward": 4e-3,
        "odom_q_lateral": 2e-4,
        "odom_q_turn": 3e-3,
        "range_std": 0.1,
        "range_scale": 1.0,
        "init_vel_std": 1.0,
    },
}
