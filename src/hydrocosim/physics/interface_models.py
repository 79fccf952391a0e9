"""The mechanism's side of the interface models across a step (docs/master.md): each actuator's generalized force
taken as linear in the joint's motion and in time over the step, from the slopes the actuator reports (a
HydraulicCylinder's dQ_dq, dQ_dqd, dQ_dt, the Mechanism's inputs K, D, dQdt)."""


def impedance_torques(tau, imp, dt, y, y0):
    """Q_k + dQdt_k dt + K_k (q_k - q0_k) + D_k (qd_k - qd0_k): each actuator's force a time dt into the step, from
    the state y0 = (q0, qd0) at its start; imp holds (K_k, D_k, dQdt_k) per joint."""
    n = len(tau)
    torque = []
    for k in range(n):
        stiffness, damping, rate = imp[k]
        t0, q, q0, qd, qd0 = tau[k], y[k], y0[k], y[n + k], y0[n + k]
        torque.append(t0 + rate * dt + stiffness * (q - q0) + damping * (qd - qd0))
    return torque
