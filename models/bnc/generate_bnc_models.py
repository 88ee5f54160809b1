"""Generate the BNC plug, BNC jack, task board and plug gantry models (SDF + convex .obj).

Run from the repository root:  ``.venv/bin/python models/bnc/generate_bnc_models.py``.
The generated files are committed; this script documents exactly how they were made.

Geometry (all sizes in metres; BNC per IEC 61169-8, rounded):

* Jack (static, on the task board), frame ``jack_top`` J: origin at the centre of the
  jack's top face, +z out of the board.
  - outer conductor: cylinder, OD 11.0 mm, 10 mm tall; its 6.5 mm bore is shown as a
    dark disc (visual only: the plug has no centre pin that would enter it).
  - two bayonet lugs at ±x_J, 2.5 mm below the top face: one cylinder of 1.6 mm
    diameter through the axis whose ends stand 1.2 mm proud of the conductor (tip radius
    6.7 mm).
  - a hex-nut collar (cylinder, 16 mm) at the foot.
* Plug (moves), frame ``plug_tip`` P = the compliance centre: origin at the centre of the
  plug's inner ceiling (where it seats on the jack's top face), +z out of the mouth.
  - body: cylinder, OD 14.5 mm, 25 mm long, behind the ceiling; ``plug_mount`` at its
    back face is welded to the arm's flange (or the gantry's tool link).
  - coupling sleeve: ID 11.4 mm (radial clearance 0.2 mm on the 11.0 mm jack), OD
    14.5 mm, 7 mm deep, with a 0.1 mm x 45 deg edge break (lead-in chamfer) at the mouth. It is built
    from convex annular-sector prisms (the chord of each inner face touches the 5.7 mm
    radius at its middle, so the clearance is 0.20-0.25 mm everywhere).
  - two L-shaped bayonet slots cut through the sleeve: an axial slot 20 deg wide
    (2.2 mm at the lug radius; the lug is 1.6 mm) centred at +-90 deg from the plug's x
    axis, open at the mouth; and a circumferential slot 2.0 mm high (lug 1.6 mm) that
    runs 90 deg from the bottom of the axial slot to a closed end that stops the lug
    exactly at 0 deg. When seated
    and turned to the end of the slot the plug is locked; that pose is the target frame.

Contact: point contact (SAP). Every collision geometry carries
``drake:point_contact_stiffness`` so that a 10 N contact penetrates about 0.02 mm, far
below the 0.2 mm clearance (Drake's default penetration allowance of 1 mm would swallow
the whole clearance).
"""
from __future__ import annotations

import math
from pathlib import Path

HERE = Path(__file__).resolve().parent
MESH_DIR = HERE / "meshes"

# ---- dimensions ---------------------------------------------------------------------------
JACK_R = 0.0055            # jack outer conductor radius (OD 11.0 mm)
JACK_H = 0.010             # conductor height above the collar
JACK_BORE_R = 0.00325      # outer conductor ID 6.5 mm (visual)
COLLAR_R, COLLAR_H = 0.008, 0.003
LUG_R = 0.0008             # lug radius (1.6 mm diameter)
LUG_TIP = 0.0067           # lug tip radius
LUG_DEPTH = 0.0025         # lug axis below the jack's top face

SLEEVE_RIN = 0.0057        # ID 11.4 mm: radial clearance 0.2 mm
SLEEVE_ROUT = 0.00725      # OD 14.5 mm
SLEEVE_DEPTH = 0.007
CHAMFER = 0.0001           # lead-in chamfer at the mouth (radial = axial): an edge break
BODY_LEN = 0.025
SLOT_HALF_DEG = 10.0       # axial slot half-width (deg)
BAND = (0.0015, 0.0035)    # circumferential slot: z range in P (lug 1.7..3.3 mm)
ENTRY_DEG = 90.0           # axial slot centre (and +180)
LOCK_DEG = 0.0             # lug angle in P when locked (and +180)
# The circumferential slot's closed end: the lug (radius 0.8 mm) touches the end face at
# the sleeve's inner radius when its axis is at LOCK_DEG, so the stop IS the locked pose.
MAX_SECTOR_DEG = 15.0
SLOT_END_DEG = LOCK_DEG - math.degrees(math.asin(0.0008 / 0.0057))  # -8.07 deg

POINT_STIFFNESS = 1.0e6    # N/m per geometry (pair: 5e5 N/m in series)
HC_DISSIPATION = 5.0       # s/m (Hunt-Crossley, used by the lagged approximation)
RELAXATION_TIME = 0.002    # s (used by the sap approximation)
MU = 0.3                   # nickel-plated brass on brass, dry


def proximity(mu: float = MU, stiffness: float = POINT_STIFFNESS) -> str:
    return f"""<drake:proximity_properties>
          <drake:point_contact_stiffness>{stiffness:g}</drake:point_contact_stiffness>
          <drake:hunt_crossley_dissipation>{HC_DISSIPATION:g}</drake:hunt_crossley_dissipation>
          <drake:relaxation_time>{RELAXATION_TIME:g}</drake:relaxation_time>
          <drake:mu_dynamic>{mu:g}</drake:mu_dynamic>
          <drake:mu_static>{mu:g}</drake:mu_static>
        </drake:proximity_properties>"""


def material(rgba: str) -> str:
    return f"<material><diffuse>{rgba}</diffuse></material>"


# ---- sleeve decomposition -------------------------------------------------------------------
def _solid_z_intervals(theta_deg: float) -> list[tuple[float, float]]:
    """Axial intervals (z in P) where the sleeve wall is solid at angle theta (cell centre)."""
    t = theta_deg % 180.0  # the two slots are 180 deg apart
    in_axial = abs(t - ENTRY_DEG) < SLOT_HALF_DEG
    lo, hi = sorted((SLOT_END_DEG, ENTRY_DEG + SLOT_HALF_DEG))
    in_circ = lo < t < hi or lo < t - 180.0 < hi
    if in_axial:
        return [(0.0, BAND[0])]
    if in_circ:
        return [(0.0, BAND[0]), (BAND[1], SLEEVE_DEPTH)]
    return [(0.0, SLEEVE_DEPTH)]


def sleeve_cells() -> list[tuple[float, float]]:
    """Angular cells (deg) whose edges include every slot edge, each at most 15 deg."""
    edges = set()
    for base in (0.0, 180.0):
        for e in (ENTRY_DEG - SLOT_HALF_DEG, ENTRY_DEG + SLOT_HALF_DEG, SLOT_END_DEG):
            edges.add(round((base + e) % 360.0, 9))
    edges = sorted(edges)
    cells = []
    for a, b in zip(edges, edges[1:] + [edges[0] + 360.0]):
        n = max(1, math.ceil((b - a) / MAX_SECTOR_DEG - 1e-9))
        for i in range(n):
            cells.append((a + (b - a) * i / n, a + (b - a) * (i + 1) / n))
    return cells


def sector_prism_obj(t0: float, t1: float, z0: float, z1: float) -> str:
    """A convex annular-sector prism; if it reaches the mouth, its inner face flares by
    the chamfer (the solid region r >= r_in(z) with r_in convex in z stays convex)."""
    half = math.radians(t1 - t0) / 2.0
    r_in = SLEEVE_RIN / math.cos(half)  # the inner chord touches SLEEVE_RIN at mid-cell
    profile = [(r_in, z0)]
    if z1 >= SLEEVE_DEPTH - 1e-12 and z1 - z0 > CHAMFER:
        profile += [(r_in, z1 - CHAMFER), ((SLEEVE_RIN + CHAMFER) / math.cos(half), z1)]
    else:
        profile += [(r_in, z1)]
    profile += [(SLEEVE_ROUT, z1), (SLEEVE_ROUT, z0)]
    verts = []
    for t in (math.radians(t0), math.radians(t1)):
        for r, z in profile:
            verts.append((r * math.cos(t), r * math.sin(t), z))
    k = len(profile)
    faces = [list(range(k, 0, -1)), list(range(k + 1, 2 * k + 1))]
    for i in range(k):
        j = (i + 1) % k
        faces.append([i + 1, j + 1, j + 1 + k, i + 1 + k])
    lines = ["# convex sleeve piece, generated by generate_bnc_models.py"]
    lines += [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in verts]
    lines += ["f " + " ".join(str(i) for i in f) for f in faces]
    return "\n".join(lines) + "\n"


def sleeve_pieces() -> list[tuple[str, float, float, float, float]]:
    pieces = []
    for c, (t0, t1) in enumerate(sleeve_cells()):
        mid = 0.5 * (t0 + t1)
        for k, (z0, z1) in enumerate(_solid_z_intervals(mid)):
            pieces.append((f"sleeve_{c:02d}_{k}", t0, t1, z0, z1))
    return pieces


# ---- SDF writers ------------------------------------------------------------------------------
def plug_sdf(pieces) -> str:
    geoms = []
    for name, *_ in pieces:
        uri = f"package://kgrl_drake_models/bnc/meshes/{name}.obj"
        geoms.append(f"""
      <collision name="{name}">
        <geometry><mesh><uri>{uri}</uri><drake:declare_convex/></mesh></geometry>
        {proximity()}
      </collision>
      <visual name="{name}_visual">
        <geometry><mesh><uri>{uri}</uri></mesh></geometry>
        {material("0.78 0.78 0.80 1")}
      </visual>""")
    m, com_z = 0.030, -0.010
    ixx = m * (3 * SLEEVE_ROUT**2 + (BODY_LEN + SLEEVE_DEPTH) ** 2) / 12.0
    izz = m * SLEEVE_ROUT**2 / 2.0
    return f"""<?xml version="1.0"?>
<!-- BNC plug (male), generated by models/bnc/generate_bnc_models.py; see its docstring
     for every dimension. Frame plug_tip = the compliance centre P (inner ceiling centre,
     +z out of the mouth); plug_mount = the back face, welded to the flange. -->
<sdf version="1.9">
  <model name="bnc_plug">
    <link name="plug_body">
      <inertial>
        <pose>0 0 {com_z} 0 0 0</pose>
        <mass>{m}</mass>
        <inertia><ixx>{ixx:.4e}</ixx><iyy>{ixx:.4e}</iyy><izz>{izz:.4e}</izz>
          <ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
      </inertial>
      <collision name="body">
        <pose>0 0 {-BODY_LEN / 2} 0 0 0</pose>
        <geometry><cylinder><radius>{SLEEVE_ROUT}</radius><length>{BODY_LEN}</length></cylinder></geometry>
        {proximity()}
      </collision>
      <visual name="body_visual">
        <pose>0 0 {-BODY_LEN / 2} 0 0 0</pose>
        <geometry><cylinder><radius>{SLEEVE_ROUT}</radius><length>{BODY_LEN}</length></cylinder></geometry>
        {material("0.70 0.70 0.72 1")}
      </visual>
      <visual name="centre_pin_visual">
        <pose>0 0 0.0005 0 0 0</pose>
        <geometry><cylinder><radius>0.0005</radius><length>0.001</length></cylinder></geometry>
        {material("0.85 0.70 0.30 1")}
      </visual>{"".join(geoms)}
    </link>
    <frame name="plug_tip" attached_to="plug_body"><pose>0 0 0 0 0 0</pose></frame>
    <frame name="plug_mount" attached_to="plug_body"><pose>0 0 {-BODY_LEN} 0 0 0</pose></frame>
  </model>
</sdf>
"""


def jack_sdf() -> str:
    lug_len = 2 * LUG_TIP
    return f"""<?xml version="1.0"?>
<!-- BNC jack (female, panel mount), generated by models/bnc/generate_bnc_models.py.
     Frame jack_top = J (centre of the top face, +z out of the board); jack_base is the
     foot of the collar, welded to the task board. Lugs along +-x_J. -->
<sdf version="1.9">
  <model name="bnc_jack">
    <link name="jack_body">
      <inertial><mass>0.02</mass>
        <inertia><ixx>1e-6</ixx><iyy>1e-6</iyy><izz>1e-6</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
      </inertial>
      <collision name="conductor">
        <pose>0 0 {-JACK_H / 2} 0 0 0</pose>
        <geometry><cylinder><radius>{JACK_R}</radius><length>{JACK_H}</length></cylinder></geometry>
        {proximity()}
      </collision>
      <visual name="conductor_visual">
        <pose>0 0 {-JACK_H / 2} 0 0 0</pose>
        <geometry><cylinder><radius>{JACK_R}</radius><length>{JACK_H}</length></cylinder></geometry>
        {material("0.85 0.72 0.35 1")}
      </visual>
      <visual name="bore_visual">
        <pose>0 0 0.00005 0 0 0</pose>
        <geometry><cylinder><radius>{JACK_BORE_R}</radius><length>0.0001</length></cylinder></geometry>
        {material("0.12 0.12 0.12 1")}
      </visual>
      <collision name="lugs">
        <pose>0 0 {-LUG_DEPTH} 0 1.5707963267948966 0</pose>
        <geometry><cylinder><radius>{LUG_R}</radius><length>{lug_len}</length></cylinder></geometry>
        {proximity()}
      </collision>
      <visual name="lugs_visual">
        <pose>0 0 {-LUG_DEPTH} 0 1.5707963267948966 0</pose>
        <geometry><cylinder><radius>{LUG_R}</radius><length>{lug_len}</length></cylinder></geometry>
        {material("0.60 0.60 0.62 1")}
      </visual>
      <collision name="collar">
        <pose>0 0 {-JACK_H - COLLAR_H / 2} 0 0 0</pose>
        <geometry><cylinder><radius>{COLLAR_R}</radius><length>{COLLAR_H}</length></cylinder></geometry>
        {proximity()}
      </collision>
      <visual name="collar_visual">
        <pose>0 0 {-JACK_H - COLLAR_H / 2} 0 0 0</pose>
        <geometry><cylinder><radius>{COLLAR_R}</radius><length>{COLLAR_H}</length></cylinder></geometry>
        {material("0.55 0.55 0.58 1")}
      </visual>
    </link>
    <frame name="jack_top" attached_to="jack_body"><pose>0 0 0 0 0 0</pose></frame>
    <frame name="jack_base" attached_to="jack_body"><pose>0 0 {-(JACK_H + COLLAR_H)} 0 0 0</pose></frame>
  </model>
</sdf>
"""


def board_sdf() -> str:
    return f"""<?xml version="1.0"?>
<!-- Task board (NIST task board 1 style plate), generated by generate_bnc_models.py.
     Frame board_top: centre of the top face. -->
<sdf version="1.9">
  <model name="task_board">
    <link name="board">
      <inertial><mass>2.0</mass>
        <inertia><ixx>0.01</ixx><iyy>0.01</iyy><izz>0.01</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
      </inertial>
      <collision name="plate">
        <pose>0 0 -0.01 0 0 0</pose>
        <geometry><box><size>0.20 0.20 0.02</size></box></geometry>
        {proximity(mu=0.5, stiffness=1e6)}
      </collision>
      <visual name="plate_visual">
        <pose>0 0 -0.01 0 0 0</pose>
        <geometry><box><size>0.20 0.20 0.02</size></box></geometry>
        {material("0.25 0.32 0.45 1")}
      </visual>
    </link>
    <frame name="board_top" attached_to="board"><pose>0 0 0 0 0 0</pose></frame>
  </model>
</sdf>
"""


def gantry_sdf() -> str:
    """A 6-DoF Cartesian gantry: prismatic x, y, z then revolute z, y, x (intrinsic ZYX),
    so that its joint positions ARE the pose p = [x y z a_z a_y a_x] of the tool in the
    gantry base frame. Each joint has a PD-controlled actuator (drake:controller_gains),
    which SAP integrates implicitly: a joint-space (= Cartesian) impedance."""
    axes = [("x", "prismatic", "1 0 0"), ("y", "prismatic", "0 1 0"), ("z", "prismatic", "0 0 1"),
            ("rz", "revolute", "0 0 1"), ("ry", "revolute", "0 1 0"), ("rx", "revolute", "1 0 0")]
    links = ["gantry_base", "gantry_x", "gantry_y", "gantry_z", "gantry_rz", "gantry_ry",
             "gantry_tool"]
    masses = [1.0, 0.2, 0.2, 0.2, 0.02, 0.02, 0.02]
    out = []
    for name, m in zip(links, masses):
        i = 1e-5 if m < 0.1 else 1e-4
        out.append(f"""    <link name="{name}">
      <inertial><mass>{m}</mass>
        <inertia><ixx>{i}</ixx><iyy>{i}</iyy><izz>{i}</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
      </inertial>
    </link>""")
    for (suffix, kind, axis), parent, child in zip(axes, links[:-1], links[1:]):
        lin = kind == "prismatic"
        p, d, effort = ("2000", "60", "40") if lin else ("20", "0.4", "2")
        out.append(f"""    <joint name="gantry_joint_{suffix}" type="{kind}">
      <parent>{parent}</parent><child>{child}</child>
      <axis><xyz>{axis}</xyz>
        <limit><lower>-1e3</lower><upper>1e3</upper><effort>{effort}</effort></limit>
        <dynamics><damping>0</damping></dynamics>
      </axis>
      <drake:controller_gains p="{p}" d="{d}"/>
    </joint>""")
    body = "\n".join(out)
    return f"""<?xml version="1.0"?>
<!-- 6-DoF Cartesian gantry that carries the BNC plug when no arm is used (driver:
     gantry). Generated by models/bnc/generate_bnc_models.py. Gains here are defaults; the
     builder overrides them from the scenario. -->
<sdf version="1.9">
  <model name="bnc_gantry">
{body}
  </model>
</sdf>
"""


def main() -> None:
    MESH_DIR.mkdir(parents=True, exist_ok=True)
    for old in MESH_DIR.glob("sleeve_*.obj"):
        old.unlink()
    pieces = sleeve_pieces()
    for name, t0, t1, z0, z1 in pieces:
        (MESH_DIR / f"{name}.obj").write_text(sector_prism_obj(t0, t1, z0, z1))
    (HERE / "bnc_plug.sdf").write_text(plug_sdf(pieces))
    (HERE / "bnc_jack.sdf").write_text(jack_sdf())
    (HERE / "task_board.sdf").write_text(board_sdf())
    (HERE / "bnc_gantry.sdf").write_text(gantry_sdf())
    print(f"wrote {len(pieces)} sleeve pieces and 4 SDF files to {HERE}")


if __name__ == "__main__":
    main()
