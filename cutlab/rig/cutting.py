"""The cutting-resistance model: what the material does to the knife, every physics step.

MuJoCo does not cut, so this model computes the force and torque that the object exerts on the
blade and the rig applies them to the knife body (``xfrc_applied``), where the wrist F/T sensor
measures them like a real one. The model, from the cutting-mechanics literature:

* **Crack-depth grid.** The object is divided along Y into cells fixed to the object (the blade
  slides over them while sawing). Each cell keeps the height ``z_c`` its crack front has reached;
  it only ever goes down.
* **Elastic indentation that yields into fracture** (the weakening springs of DiSECt, Heiden et
  al. 2021). Below the front the edge compresses the material with a spring of stiffness ``K``
  per unit edge length (N/m^2: the layer's modulus in series with the object's support,
  ``RigConfig.support_stiffness``), with a parallel damper of relaxation time
  ``RigConfig.contact_relaxation_time`` (plant tissue is viscoelastic). The force per unit
  length ``q = K delta + K tau delta_dot`` is limited by what fracture needs, ``q_y``; where it
  would exceed it the crack advances until ``q = q_y``. The force is evaluated at the step's
  midpoint (it is held over the step). Crack growth is thus set by positions, never by
  dividing by a velocity, so stroke reversals are harmless.
* **Fracture energy.** Pressing straight, ``q_y = R`` (toughness, J/m^2 = N/m): creating cut area
  ``dA`` costs ``R dA`` (Atkins 2009, *The Science and Engineering of Cutting*).
* **Slicing** lowers the push force: with the slice/push ratio ``xi = |v_y| / (|v_z| + v_xi)``,
  Atkins, Xu & Jeronimidis (2004) give ``q_y = R / (1 + xi^2)`` for a frictionless blade, with the
  balance of the fracture work done by the tangential force ``q_t = R (1 - g) / xi``. That form
  makes cutting nearly free at the ratios sawing reaches (xi ~ 5-20), which real knives do not
  show: edge friction ``mu`` (the layer's kinetic coefficient) limits how much of the tangential
  motion the edge turns into crack opening. We use the effective ratio
  ``xi_e = xi / sqrt(1 + (mu xi)^2)``, which follows ``xi`` at low ratios and saturates at
  ``1/mu``, so ``g = 1 / (1 + xi_e^2) >= mu^2 / (1 + mu^2)``. The tangential force keeps the energy
  balance ``q_y v_z + q_t |v_y| = R v_z``: ``q_t = R xi / ((1 + mu^2 xi^2) (1 + xi_e^2))``,
  bounded for every ``xi``, for a crack that grows with the descent; it is scaled by the crack's
  growth rate over the descent rate (at most 1), so it fades continuously when growth stops.
* **Face friction.** The cut faces press on both blade faces with the layer's face pressure; the
  normal force is proportional to the embedded area. Friction follows the LuGre bristle model
  (Canudas de Wit et al. 1995): a real stick phase (the bristles act as a stiff spring up to the
  static limit), static above kinetic with a Stribeck curve, a viscous term per layer, and a
  stiction gain that grows with the contact's age (rate-and-state aging: starchy food grips a
  blade that rests, and a slip of ~0.5 mm breaks the grip). The bristle ODE is integrated
  exactly over a step for the current velocity, so it is stable at any timestep.
* **Hollow layers** give nothing; a cavity lets the crack front drop to the next material below.
* **Where forces act.** Edge forces act on the edge at their centroid along Y, face forces at the
  centroid of the embedded area; the torque ``r x F`` about the knife's centre of mass is applied
  with them, so the wrist sensor reads the moments of a force at the blade.

Material tables are precomputed per cell on a Z grid, so a step is one compiled loop over the
cells (numba), about a microsecond.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from cutlab.rig.config import RigConfig
from cutlab.rig.objects import ObjectInstance

# Rows of the per-cell tables (value of the material in a Z cell).
C_TOUGH, C_STIFF, C_MUK, C_MATERIAL, C_RUN_TOP = range(5)
# Rows of the per-node tables (integrals from a Z node up to the top of the column).
N_PRESS, N_PRESS_MUS, N_PRESS_MUK, N_VISC, N_PRESS_DWELL, N_PRESS_TAU, N_TOUGH = range(7)
# Slots of the parameter vector.
(P_Y0, P_DY, P_Z0, P_DZ, P_HALF_BLADE, P_XI_V, P_SIGMA0, P_SIGMA1, P_V_STRIBECK, P_V_DWELL,
 P_DT, P_ENABLED, P_TAU_CONTACT, P_HOLDER_DAMPING) = range(14)
N_PARAMS = 14
# Slots of the state vector.
(S_BRISTLE_Y, S_BRISTLE_Z, S_DWELL, S_FRICTION_WORK, S_NORMAL, S_FZ_EDGE, S_FY_EDGE, S_FY_FACE,
 S_FZ_FACE, S_IN_CONTACT, S_DAMPING) = range(11)
N_STATE = 11
NO_MATERIAL = -1.0e9  # "no material below" marker in the run-top table


@dataclass
class CuttingTables:
    """Material tables of one object instance on the rig's grids.

    Attributes:
        cells: ``5 x ny x nz`` per-cell values: toughness (J/m^2), indentation stiffness (N/m^2),
            kinetic friction of the edge (1), material flag (1 or 0), and the top (m, object
            frame: z above the table) of the nearest material run at or below the cell.
        nodes: ``ny x (nz + 1) x 7`` integrals from each Z node to the column's top, over material:
            face pressure (N/m), pressure x mu_s, pressure x mu_k, viscosity (Pa s), pressure x
            dwell stiction, pressure x dwell time (N s/m), toughness (N).
        top: ``ny`` height of each column's material top above the table (m); NO_MATERIAL where a
            column has none.
        y0: world Y of the grid's first cell boundary (m). dy, dz: cell sizes (m).
    """

    cells: np.ndarray
    nodes: np.ndarray
    top: np.ndarray
    y0: float
    dy: float
    dz: float

    @property
    def ny(self) -> int:
        return int(self.top.shape[0])

    def cell_centres_y(self) -> np.ndarray:
        """World Y of the cell centres (m), ``ny``."""
        return self.y0 + (np.arange(self.ny) + 0.5) * self.dy


def build_tables(instance: ObjectInstance, config: RigConfig) -> CuttingTables:
    """Sample the instance's layers onto the crack grid (Y) and the material grid (Z)."""
    obj = instance.object_class
    width, height = obj.shape.width, obj.shape.height
    ny, nz = config.grid_cells, config.depth_cells
    dy, dz = width / ny, height / nz
    yc = (np.arange(ny) + 0.5) * dy - 0.5 * width  # cell centres relative to the object centre
    zc = (np.arange(nz) + 0.5) * dz - 0.5 * height
    layer_idx = obj.layer_at(obj.shape.rho(yc[:, None], zc[None, :]))  # ny x nz

    nl = len(obj.layers)
    props = np.zeros((nl + 1, 9))  # last row: outside the object (no material)
    for i, layer in enumerate(obj.layers):
        if layer.hollow:
            continue
        mu = config.friction_scale  # one factor for static, kinetic and dwell: their order holds
        props[i] = (layer.toughness * config.toughness_scale, layer.indentation_stiffness,
                    layer.kinetic_friction * mu, 1.0, layer.face_pressure * config.face_pressure_scale,
                    layer.static_friction * mu, layer.viscosity, layer.dwell_stiction * mu, layer.dwell_time)
    p = props[np.where(layer_idx < 0, nl, layer_idx)]  # ny x nz x 9
    material = p[..., 3] > 0

    cells = np.zeros((5, ny, nz))
    cells[C_TOUGH] = p[..., 0]
    e_mod = p[..., 1]
    k_edge = e_mod / (1.0 + e_mod / config.support_stiffness)  # material and support in series
    cells[C_STIFF] = np.where(material, k_edge, 1.0)
    cells[C_MUK] = p[..., 2]
    cells[C_MATERIAL] = material
    cells[C_RUN_TOP] = _run_tops(material, dz)

    press = p[..., 4]
    per_cell = np.stack([press, press * p[..., 5], press * p[..., 2], p[..., 6],
                         press * p[..., 7], press * p[..., 8], p[..., 0]]) * dz  # 7 x ny x nz
    nodes = np.zeros((ny, nz + 1, 7))
    # nodes[i, j] = sum over cells k >= j (from node j up to the top of the grid); the seven
    # integrals of a node sit together so one interpolation serves them all.
    nodes[:, :nz, :] = np.cumsum(per_cell[:, :, ::-1], axis=2)[:, :, ::-1].transpose(1, 2, 0)

    has = material.any(axis=1)
    top = np.where(has, nz - np.argmax(material[:, ::-1], axis=1), 0) * dz
    top = np.where(has, top, NO_MATERIAL)
    y0 = instance.y_offset - 0.5 * width
    return CuttingTables(cells=cells, nodes=nodes, top=top.astype(np.float64), y0=y0, dy=dy, dz=dz)


@njit(cache=True)
def _run_tops(material, dz):
    """Top (m) of the nearest material run at or below each cell, ``ny x nz``.

    A material cell gets the top of its own run, an air or cavity cell the top of the run below
    it (NO_MATERIAL when there is none): where a crack front in a cavity drops to.
    """
    ny, nz = material.shape
    out = np.full((ny, nz), NO_MATERIAL)
    tops = np.empty(nz)
    for i in range(ny):
        run_top = NO_MATERIAL
        for k in range(nz - 1, -1, -1):  # downwards: the top of the run each cell is in
            if material[i, k] and (k == nz - 1 or not material[i, k + 1]):
                run_top = (k + 1) * dz
            tops[k] = run_top
        current = NO_MATERIAL
        for k in range(nz):  # upwards: air cells inherit the run below
            if material[i, k]:
                current = tops[k]
            out[i, k] = current
    return out


def make_params(tables: CuttingTables, config: RigConfig) -> np.ndarray:
    """The kernel's parameter vector (see the ``P_*`` slots)."""
    k = config.knife
    params = np.zeros(N_PARAMS)
    params[P_Y0] = tables.y0
    params[P_DY] = tables.dy
    params[P_Z0] = config.table_height
    params[P_DZ] = tables.dz
    params[P_HALF_BLADE] = 0.5 * k.blade_length
    params[P_XI_V] = k.xi_velocity
    params[P_SIGMA0] = k.bristle_stiffness
    params[P_SIGMA1] = k.bristle_damping
    params[P_V_STRIBECK] = k.stribeck_velocity
    params[P_V_DWELL] = k.dwell_slip_distance
    params[P_DT] = config.physics_dt
    params[P_ENABLED] = 1.0 if config.cutting else 0.0
    params[P_TAU_CONTACT] = config.contact_relaxation_time
    params[P_HOLDER_DAMPING] = config.robot.holder_damping
    return params


@njit(cache=True, inline="always")
def _node_span(s, nz):
    """The node pair ``j, j + 1`` and weight ``w`` that interpolate at ``s = z / dz``, clamped to
    the grid's ends by a weight of 0 or 1: ``(1 - w) a + w b`` is then exactly the end node (the
    tables are finite), so the interpolation needs no branch on ``w``. A NaN height (a state gone
    non-finite, which the rig's health check ends the trial on) reads the first node, never
    outside the table."""
    if not s > 0.0:
        return 0, 0.0
    if s >= nz:
        return nz - 1, 1.0
    j = int(s)
    return j, s - j


# error_model="numpy": a division by zero gives IEEE inf/NaN instead of numba checking every
# divisor to raise Python's ZeroDivisionError; the same bits for every other division.
# _nrt=False: the kernel allocates nothing and keeps no array, so it needs none of numba's
# reference counting, which otherwise costs an atomic increment and decrement of each of its eleven
# array arguments per call (~0.13 us of a ~1 us step in a trial's states). ``_nrt`` is numba's
# own target option (numba.core.options.DefaultOptions), underscored and not in its user guide:
# numba is pinned below 1.0, and the rig's tests fail loudly if a release drops it.
@njit(cache=True, error_model="numpy", _nrt=False)
def cutting_step(cells, nodes, top, zc, params, state, qpos, qvel, com, edge_dz, xfrc, dof_damping):
    """Advance the cut by one physics step and write the force on the knife into ``xfrc``.

    Args:
        cells, nodes, top: :class:`CuttingTables` arrays.
        zc: ``ny`` crack-front heights above the table (m); updated in place (only decreases).
        params: ``N_PARAMS`` vector (``P_*`` slots).
        state: ``N_STATE`` vector (``S_*`` slots): bristle deflection (m), dwell time (s), the
            friction's work (J) and the last step's force components (N); updated in place. (The
            fracture energy is the crack profile's: :meth:`CuttingModel.fracture_energy`.)
        qpos, qvel: MuJoCo ``qpos``/``qvel`` views (joints in ``mjcf.JOINTS`` order).
        com: knife centre of mass in the world (m), 3 (MuJoCo ``xipos`` row).
        edge_dz: z of the edge relative to the knife body frame (m).
        xfrc: the knife's ``xfrc_applied`` row, 6: force (N) and torque (N m) at the CoM.
        dof_damping: MuJoCo ``model.dof_damping`` view: the velocity-proportional part of the face
            friction is handed to the integrator as damping of the holder joints (``implicitfast``
            treats it implicitly), since explicitly it grows stiffer than a step can integrate
            once the faces press with tens of N; the wrist's share of that force stays explicit.
    """
    if params[P_ENABLED] == 0.0:
        return  # switched off: leave xfrc to whoever set it (tests push the knife by hand)
    dy = params[P_DY]
    dz = params[P_DZ]
    ny = top.shape[0]
    nz = cells.shape[2]
    ex = qpos[0]
    ey = qpos[1] + qpos[3]
    ez = qpos[2] + qpos[4] + edge_dz
    vy = qvel[1] + qvel[3]
    vz = qvel[2] + qvel[4]
    dt = params[P_DT]
    # The force is held over the coming step: evaluate it at the step's midpoint, not its start,
    # which removes the one-step lag of an explicit contact force (first-order in dt otherwise).
    ey += 0.5 * vy * dt
    ez += 0.5 * vz * dt
    z_edge = ez - params[P_Z0]

    v_ref = abs(vz) + params[P_XI_V]
    xi = abs(vy) / v_ref
    sgn_vy = 1.0 if vy > 0.0 else (-1.0 if vy < 0.0 else 0.0)

    fz_edge = 0.0
    fy_edge = 0.0
    y_moment_edge = 0.0  # sum of |edge force| * y, for the centroid
    w_edge = 0.0
    press = 0.0
    press_mus = 0.0
    press_muk = 0.0
    visc = 0.0
    press_dwell = 0.0
    press_tau = 0.0
    y_moment_face = 0.0
    z_moment_face = 0.0
    y_lo = ey - params[P_HALF_BLADE]
    y_hi = ey + params[P_HALF_BLADE]
    tau_contact = params[P_TAU_CONTACT]
    s_edge = z_edge / dz  # the edge's Z node, the same for every column
    growth_unit = dt * v_ref  # crack growth (m) in a step that matches the descent
    # The yield and tangential forces depend on the step's slicing ratio and the cell's material
    # only: neighbouring columns mostly cut the same layer, so they are computed once per run of
    # equal (toughness, friction) (NaN: nothing computed yet).
    m_tough = np.nan
    m_mu = np.nan
    q_yield = 0.0
    qt_full = 0.0
    for i in range(ny):
        yi = params[P_Y0] + (i + 0.5) * dy
        if yi < y_lo or yi > y_hi:
            continue
        col_top = top[i]
        if col_top <= NO_MATERIAL or z_edge >= col_top:
            continue
        # Front: the highest material at or below the crack depth.
        zci = zc[i]
        s_c = zci / dz
        k_c = int(s_c - 1e-9)
        k = k_c if k_c < nz else nz - 1
        if k < 0:
            front = NO_MATERIAL
            s_f = 0.0
            kf = 0
        elif cells[C_MATERIAL, i, k] > 0.0:
            front = zci
            s_f = s_c
            kf = k_c
        else:
            front = cells[C_RUN_TOP, i, k]
            s_f = front / dz
            kf = int(s_f - 1e-9)  # material cell just below the front
        if front > z_edge:
            tough = cells[C_TOUGH, i, kf]
            stiff = cells[C_STIFF, i, kf]
            mu = cells[C_MUK, i, kf]
            if tough != m_tough or mu != m_mu:
                m_tough = tough
                m_mu = mu
                xie2 = xi * xi / (1.0 + mu * mu * xi * xi)
                q_yield = tough / (1.0 + xie2)
                qt_full = tough * xi / ((1.0 + mu * mu * xi * xi) * (1.0 + xie2))
            # Kelvin-Voigt edge contact: spring plus the tissue's viscous relaxation.
            q_damp = -stiff * tau_contact * vz
            q = stiff * (front - z_edge) + q_damp
            if q < 0.0:
                q = 0.0
            if q > q_yield:
                rest = q_yield - q_damp
                z_new = z_edge + (rest if rest > 0.0 else 0.0) / stiff
                if z_new < zci:
                    zc[i] = z_new
                    # Tangential share of the fracture work, for a crack that grows with the
                    # descent; scaled by how fast the crack grows relative to the descent (at
                    # most 1), so it fades continuously as growth stops and never spikes on a
                    # jump. (A growth of a whole unit or more needs no division: its ratio is
                    # at least 1.)
                    grown = zci - z_new
                    rate = 1.0 if grown >= growth_unit else grown / growth_unit
                    if rate > 0.0:
                        fy_edge -= sgn_vy * qt_full * rate * dy
                q = q_yield
            fz_edge += q * dy
            y_moment_edge += q * dy * yi
            w_edge += q * dy
            s_face = s_f
            z_face = front
        else:
            s_face = s_edge
            z_face = z_edge
        # Cut faces from z_face up to the column top press on the blade.
        j, w = _node_span(s_face, nz)
        v = 1.0 - w
        pr = nodes[i, j, N_PRESS] * v + nodes[i, j + 1, N_PRESS] * w
        p_mus = nodes[i, j, N_PRESS_MUS] * v + nodes[i, j + 1, N_PRESS_MUS] * w
        p_muk = nodes[i, j, N_PRESS_MUK] * v + nodes[i, j + 1, N_PRESS_MUK] * w
        p_visc = nodes[i, j, N_VISC] * v + nodes[i, j + 1, N_VISC] * w
        p_dwell = nodes[i, j, N_PRESS_DWELL] * v + nodes[i, j + 1, N_PRESS_DWELL] * w
        p_tau = nodes[i, j, N_PRESS_TAU] * v + nodes[i, j + 1, N_PRESS_TAU] * w
        if pr > 0.0:
            press += pr * dy
            press_mus += p_mus * dy
            press_muk += p_muk * dy
            press_dwell += p_dwell * dy
            press_tau += p_tau * dy
            y_moment_face += pr * dy * yi
            z_moment_face += pr * dy * 0.5 * (z_face + col_top)
        visc += p_visc * dy

    # Face friction (both faces): LuGre bristles in the Y-Z plane.
    normal = 2.0 * press
    speed = np.sqrt(vy * vy + vz * vz)
    fy_face = 0.0
    fz_face = 0.0
    if normal > 0.0:
        mus = press_mus / press
        muk = press_muk / press
        # Contact age (rate-and-state friction, Dieterich 1979; Ruina 1983): it grows with time at
        # rest and is forgotten over a slip distance D_c, d(age)/dt = 1 - |v| age / D_c,
        # integrated exactly for the step's speed. Smooth in v, unlike a reset at a threshold.
        d_c = params[P_V_DWELL]
        age = state[S_DWELL]
        if speed > 0.0:
            age_ss = d_c / speed
            state[S_DWELL] = age_ss + (age - age_ss) * np.exp(-speed * dt / d_c)
        else:
            state[S_DWELL] = age + dt
        tau = press_tau / press
        mus += press_dwell / press * (1.0 - np.exp(-state[S_DWELL] / tau))
        vs = params[P_V_STRIBECK]
        g = muk + (mus - muk) * np.exp(-(speed / vs) ** 2)
        if g < 1e-6:
            g = 1e-6
        sigma0 = params[P_SIGMA0]
        by = state[S_BRISTLE_Y]
        bz = state[S_BRISTLE_Z]
        if speed > 0.0:
            decay = np.exp(-sigma0 * speed * dt / g)
            ssy = g / sigma0 * vy / speed
            ssz = g / sigma0 * vz / speed
            nby = ssy + (by - ssy) * decay
            nbz = ssz + (bz - ssz) * decay
        else:
            nby = by
            nbz = bz
        # Bristle microdamping acts while the bristles deflect (near stick, ~1) and fades once they
        # saturate in sliding (~0): the LuGre dz/dt over v.
        phi = 1.0 - sigma0 * np.sqrt(nby * nby + nbz * nbz) / g
        if phi < 0.0:
            phi = 0.0
        damping = normal * params[P_SIGMA1] * phi + 2.0 * visc
        fy_face = -normal * sigma0 * nby
        fz_face = -normal * sigma0 * nbz
        state[S_BRISTLE_Y] = nby
        state[S_BRISTLE_Z] = nbz
    else:
        state[S_BRISTLE_Y] = 0.0
        state[S_BRISTLE_Z] = 0.0
        state[S_DWELL] = 0.0
        damping = 2.0 * visc
    # -damping * v_knife = -damping * v_wrist (explicit: the servo moves the wrist smoothly)
    #                      - damping * v_holder (implicit, as holder-joint damping).
    fy_face -= damping * qvel[1]
    fz_face -= damping * qvel[2]
    dof_damping[3] = params[P_HOLDER_DAMPING] + damping
    dof_damping[4] = params[P_HOLDER_DAMPING] + damping
    state[S_DAMPING] = damping

    fy = fy_edge + fy_face
    fz = fz_edge + fz_face
    state[S_FRICTION_WORK] -= ((fy_face - damping * qvel[3]) * vy + (fz_face - damping * qvel[4]) * vz) * dt
    state[S_NORMAL] = normal
    state[S_FZ_EDGE] = fz_edge
    state[S_FY_EDGE] = fy_edge
    state[S_FY_FACE] = fy_face
    state[S_FZ_FACE] = fz_face
    state[S_IN_CONTACT] = 1.0 if (w_edge > 0.0 or press > 0.0) else 0.0

    # Points of application and the torque about the knife's centre of mass.
    ye = y_moment_edge / w_edge if w_edge > 0.0 else ey
    yf = y_moment_face / press if press > 0.0 else ey
    zf = z_moment_face / press + params[P_Z0] if press > 0.0 else ez
    rxe, rye, rze = ex - com[0], ye - com[1], ez - com[2]
    rxf, ryf, rzf = ex - com[0], yf - com[1], zf - com[2]
    xfrc[0] = 0.0
    xfrc[1] = fy
    xfrc[2] = fz
    # r x F with F = (0, fy, fz) for each group.
    xfrc[3] = (rye * fz_edge - rze * fy_edge) + (ryf * fz_face - rzf * fy_face)
    xfrc[4] = -rxe * fz_edge - rxf * fz_face
    xfrc[5] = rxe * fy_edge + rxf * fy_face


@njit(cache=True)
def _toughness_above(nodes, zc, dz):
    """Toughness integrated over each column from ``zc`` to its top (N), ``ny``."""
    nz = nodes.shape[1] - 1
    out = np.empty(zc.shape[0])
    for i in range(zc.shape[0]):
        j, w = _node_span(zc[i] / dz, nz)
        out[i] = nodes[i, j, N_TOUGH] * (1.0 - w) + nodes[i, j + 1, N_TOUGH] * w
    return out


@njit(cache=True, _nrt=False)  # allocates nothing (see cutting_step)
def _cut_depth(zc, top, object_top):
    lowest = object_top
    for i in range(zc.shape[0]):
        if top[i] > NO_MATERIAL and zc[i] < top[i] and zc[i] < lowest:
            lowest = zc[i]
    return object_top - lowest


class CuttingModel:
    """The cut state of one object instance and the step that applies the material's forces."""

    def __init__(self, instance: ObjectInstance, config: RigConfig):
        self.tables = build_tables(instance, config)
        self.params = make_params(self.tables, config)
        self.zc = np.where(self.tables.top > NO_MATERIAL, self.tables.top, 0.0).astype(np.float64)
        self._zc0 = self.zc.copy()
        self.state = np.zeros(N_STATE)
        self.object_top = float(np.max(self.tables.top))  # m above the table

    def cut_depth(self) -> float:
        """How far below the object's top the crack has reached (m): the top minus the lowest
        front among the columns that have been cut (0 before the first cut)."""
        return _cut_depth(self.zc, self.tables.top, self.object_top)

    def fracture_energy(self) -> float:
        """Energy the cut has taken to create its crack surface so far (J): over each column, the
        toughness integrated from the front's start to where it is now, times the column width.
        Read off the crack profile, it is what a sum of every step's growth would give, without
        the kernel paying for it each step."""
        t = self.tables
        grown = _toughness_above(t.nodes, self.zc, t.dz) - _toughness_above(t.nodes, self._zc0, t.dz)
        return float(np.sum(grown) * t.dy)

    def crack_profile(self) -> np.ndarray:
        """Crack-front heights above the table per cell (m), ``ny`` (a copy)."""
        return self.zc.copy()
