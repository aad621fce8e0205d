"""The Drake scene of the ``franka_pick_place`` task and its one diagram builder.

:func:`build_diagram` (in the style of ``manipulation``'s ``MakeHardwareStation``) returns a
:class:`SimDiagram`: a discrete ``MultibodyPlant`` holding

- the Drake-ready Panda of :mod:`models.franka.drake_urdf` (the same convex collision hulls and
  finger boxes the FCL world checks; one actuator per joint with the URDF effort limits,
  87 / 12 N m and 100 N; self-collision filtered with the SRDF's disabled pairs, so that
  Drake's candidate self-collision pairs are the FCL world's 44), base welded to the world;
- the scene's obstacles (``box``, ``table``, ...) as bodies welded to the world, one body
  per obstacle so that contact results name them;
- the cube, a free body of edge ``cube_size`` and mass ``cube_mass``;
- a weld constraint hand-cube (the grasp, see :class:`DrakeSceneConfig.grasp`), active only
  while the cube is held;

and the controllers: :class:`sims.impedance.CartesianImpedanceController` for the arm,
:func:`sims.impedance.finger_controller` for the fingers, both fed by
:class:`sims.impedance.PathReference` (the planned, timed joint path).

Notation (Drake monogram): ``W`` world (= ``panda_link0``), ``T`` tool (``panda_hand_tcp``),
``C`` the cube, ``H`` the hand. Poses ``X_AB``, positions ``p_AB`` in m.

Contact model: discrete time, ``time_step`` 1 ms by default, point contact with the SAP
solver (``discrete_contact_approximation = "sap"``; SAP is needed for the coupler
constraint of the finger ``<mimic>`` and for the weld constraint of the grasp).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydrake.geometry import (
    Box,
    CollisionFilterDeclaration,
    GeometrySet,
    Meshcat,
    ProximityProperties,
)
from pydrake.geometry import Rgba as _Rgba
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import ModelInstanceIndex, SpatialInertia, UnitInertia
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Multiplexer

from models.franka.drake_urdf import drake_ready_urdf
from models.franka.task import FrankaTask, franka_task
from negfb_control.scene import Obstacle, Scene
from sims.impedance import (
    CartesianImpedanceController,
    ImpedanceConfig,
    PathReference,
    finger_controller,
)

__all__ = [
    "DrakeSceneConfig",
    "SimDiagram",
    "build_diagram",
    "add_panda",
    "add_scene_bodies",
    "ARM_JOINTS",
    "FINGER_JOINTS",
    "TOOL_FRAME",
    "HAND_BODY",
]

ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
TOOL_FRAME = "panda_hand_tcp"
HAND_BODY = "panda_hand"
CUBE_BODY = "cube"
OBSTACLE_COLOUR = (0.85, 0.35, 0.25, 1.0)
TABLE_COLOUR = (0.55, 0.45, 0.35, 1.0)
CUBE_COLOUR = (0.2, 0.45, 0.85, 1.0)


@dataclass(frozen=True)
class DrakeSceneConfig:
    """Settings of the simulated scene.

    Parameters
    ----------
    time_step
        The plant's discrete step (s); the controllers run at ``control_period``.
    control_period
        Period of the impedance and finger controllers (s); 1 ms is the Franka's 1 kHz.
    contact_model
        Drake's contact model: ``"point"`` (default, fast) or ``"hydroelastic_with_fallback"``.
    discrete_contact_approximation
        ``"sap"`` (needed for the coupler and weld constraints).
    cube_mass
        Mass of the cube (kg): a 5 cm cube of wood is about 0.08 kg.
    friction
        Static and dynamic Coulomb friction of every contact surface (rubber-padded
        fingers on a wooden cube, about 1).
    grasp
        ``"weld"``: the cube is attached to the hand by a weld constraint while it is held
        (its collision geometry stays live: its contacts with the box count); ``"friction"``:
        only the fingers' squeeze holds it, with hydroelastic contact between the finger
        pads (rigid) and the cube (compliant) -- ``contact_model`` is then
        ``"hydroelastic_with_fallback"``, every other pair stays point contact. With point
        contact alone the cube pivots about the single contact point of each pad and lands
        tilted; hydroelastic patches hold it, at several times the cost (README).
    finger_force
        Largest force of each finger (N); the Franka Hand holds 70 N continuously.
    impedance
        The arm controller's :class:`sims.impedance.ImpedanceConfig`.
    """

    time_step: float = 1e-3
    control_period: float = 1e-3
    contact_model: str = "point"
    discrete_contact_approximation: str = "sap"
    cube_mass: float = 0.1
    friction: float = 1.0
    grasp: str = "weld"
    finger_force: float = 20.0
    impedance: ImpedanceConfig = field(default_factory=ImpedanceConfig)

    def __post_init__(self) -> None:
        if not self.time_step > 0 or not self.control_period > 0:
            raise ValueError("DrakeSceneConfig.time_step and control_period must be positive")
        if self.contact_model not in ("point", "hydroelastic_with_fallback", "hydroelastic"):
            raise ValueError(f"unknown contact_model {self.contact_model!r}")
        if self.grasp not in ("weld", "friction"):
            raise ValueError(
                f"DrakeSceneConfig.grasp must be 'weld' or 'friction', got {self.grasp!r}"
            )
        if not self.cube_mass > 0 or not self.friction >= 0 or not self.finger_force > 0:
            raise ValueError("cube_mass and finger_force must be positive, friction non-negative")


@dataclass
class SimDiagram:
    """What :func:`build_diagram` returns: the diagram and handles to its named systems.

    ``obstacle_bodies`` maps a body index to the scene obstacle's name; ``robot_geometries``
    the collision geometry ids of the robot; ``weld_id`` the grasp constraint (or ``None``).
    """

    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: Any
    robot: ModelInstanceIndex
    cube: Any
    controller: CartesianImpedanceController | None
    fingers: Diagram
    reference: PathReference | None
    task: FrankaTask
    config: DrakeSceneConfig
    obstacle_bodies: dict[int, str]
    weld_id: Any
    meshcat: Meshcat | None = None
    visualizer: Any = None

    def control(self) -> tuple[CartesianImpedanceController, PathReference]:
        """The impedance controller and its reference, which a simulator drives.

        Raises
        ------
        ValueError
            For a diagram built with ``external_arm`` (the robot process's), which has neither.
        """
        if self.controller is None or self.reference is None:
            raise ValueError(
                "this diagram was built with external_arm: it has no impedance controller "
                "or reference to drive"
            )
        return self.controller, self.reference


def add_panda(plant: MultibodyPlant) -> ModelInstanceIndex:
    """Parse the Drake-ready Panda into ``plant`` and weld its base to the world."""
    (robot,) = Parser(plant).AddModels(str(drake_ready_urdf()))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0", robot))
    return robot


def _proximity(friction: float, hydroelastic: str | None = None) -> ProximityProperties:
    """Friction, and optionally ``"compliant"`` or ``"rigid"`` hydroelastic properties.

    The hydroelastic ones are used only by the hydroelastic contact models; point contact
    ignores them.
    """
    from pydrake.geometry import (
        AddCompliantHydroelasticProperties,
        AddContactMaterial,
        AddRigidHydroelasticProperties,
    )

    props = ProximityProperties()
    AddContactMaterial(friction=CoulombFriction(friction, friction), properties=props)
    if hydroelastic == "compliant":
        AddCompliantHydroelasticProperties(
            resolution_hint=0.01, hydroelastic_modulus=5e7, properties=props
        )
    elif hydroelastic == "rigid":
        AddRigidHydroelasticProperties(resolution_hint=0.01, properties=props)
    return props


def _box_inertia(mass: float, size: NDArray) -> SpatialInertia:
    return SpatialInertia(mass, np.zeros(3), UnitInertia.SolidBox(*map(float, size)))


def add_scene_bodies(
    plant: MultibodyPlant,
    scene: Scene,
    task: FrankaTask,
    friction: float = 1.0,
    cube_mass: float = 0.1,
) -> tuple[Any, dict[int, str]]:
    """Add the obstacles (welded, one body each) and the free cube to ``plant``.

    Returns ``(cube_body, {body_index: obstacle_name})``.
    """
    obstacle_bodies: dict[int, str] = {}
    for o in scene.obstacles:
        obstacle_bodies[int(_add_obstacle(plant, o, friction).index())] = o.name
    instance = plant.AddModelInstance(CUBE_BODY)
    size = task.cube_extent
    cube = plant.AddRigidBody(CUBE_BODY, instance, _box_inertia(cube_mass, size))
    plant.RegisterCollisionGeometry(
        cube, RigidTransform(), Box(*size), "cube_collision", _proximity(friction, "compliant")
    )
    plant.RegisterVisualGeometry(
        cube, RigidTransform(), Box(*size), "cube_visual", np.array(CUBE_COLOUR)
    )
    return cube, obstacle_bodies


def _add_obstacle(plant: MultibodyPlant, o: Obstacle, friction: float):
    from pydrake.geometry import Cylinder, Sphere

    instance = plant.AddModelInstance(f"obstacle_{o.name}")
    body = plant.AddRigidBody(o.name, instance, SpatialInertia.SolidSphereWithMass(1.0, 0.01))
    shape: Box | Sphere | Cylinder
    if o.shape == "box":
        assert o.size is not None, "a box has a size"
        shape = Box(*map(float, o.size))
    elif o.shape == "sphere":
        assert o.radius is not None, "a sphere has a radius"
        shape = Sphere(float(o.radius))
    else:
        assert o.radius is not None and o.height is not None, "a 3-D cylinder has both"
        shape = Cylinder(float(o.radius), float(o.height))
    colour = TABLE_COLOUR if o.name == "table" else OBSTACLE_COLOUR
    plant.RegisterCollisionGeometry(
        body, RigidTransform(), shape, f"{o.name}_collision", _proximity(friction)
    )
    plant.RegisterVisualGeometry(
        body, RigidTransform(), shape, f"{o.name}_visual", np.array(colour)
    )
    plant.WeldFrames(
        plant.world_frame(), body.body_frame(), RigidTransform(np.asarray(o.center, dtype=float))
    )
    return body


def _filter_base_on_table(
    plant: MultibodyPlant,
    scene_graph: Any,
    robot: ModelInstanceIndex,
    obstacle_bodies: dict[int, str],
) -> None:
    """The base stands on the table (the FCL world allows the same pair)."""
    from pydrake.multibody.tree import BodyIndex

    base = plant.GetBodyByName("panda_link0", robot)
    for idx, name in obstacle_bodies.items():
        if name == "table":
            table = plant.get_body(BodyIndex(idx))
            ids = list(plant.GetCollisionGeometriesForBody(base)) + list(
                plant.GetCollisionGeometriesForBody(table)
            )
            scene_graph.collision_filter_manager().Apply(
                CollisionFilterDeclaration().ExcludeWithin(GeometrySet(ids))
            )


def build_diagram(
    scene: Scene,
    config: DrakeSceneConfig | None = None,
    meshcat: Meshcat | None = None,
    external_arm: bool = False,
) -> SimDiagram:
    """Build the simulation of ``scene`` (a Franka scene with a ``[franka]`` table).

    Parameters
    ----------
    scene
        The ``franka_pick_place`` scene or one like it.
    config
        :class:`DrakeSceneConfig` (defaults if omitted).
    meshcat
        If given, a ``MeshcatVisualizer`` draws the illustration geometry into it.
    external_arm
        The robot alone (:mod:`sims.robot_sim`): no impedance controller and no
        reference; the diagram's input ports ``arm_torque`` (7, N m) and
        ``hand_reference`` (:data:`sims.impedance.REF_SIZE`, of which the finger
        controller reads the finger target) are fixed from outside.

    Returns
    -------
    SimDiagram
        Systems named ``plant``, ``scene_graph``, ``reference``, ``impedance_controller``,
        ``finger_controller``; the reference holds no path until
        :meth:`sims.impedance.PathReference.set_path`. With ``external_arm``,
        ``controller`` and ``reference`` are ``None``.
    """
    cfg = config or DrakeSceneConfig()
    task = franka_task(scene)
    builder = DiagramBuilder()
    contact_model = "hydroelastic_with_fallback" if cfg.grasp == "friction" else cfg.contact_model
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(
            time_step=cfg.time_step,
            contact_model=contact_model,
            discrete_contact_approximation=cfg.discrete_contact_approximation,
        ),
        builder,
    )
    plant.set_name("plant")
    scene_graph.set_name("scene_graph")
    robot = add_panda(plant)
    cube, obstacle_bodies = add_scene_bodies(plant, scene, task, cfg.friction, cfg.cube_mass)
    tool = plant.GetFrameByName(TOOL_FRAME, robot)
    hand, X_HT = tool.body(), tool.GetFixedPoseInBodyFrame()  # the tcp link is a body of its own
    weld_id = None
    if cfg.grasp == "weld":
        # cube centre at the tool point, cube axes along the tool's: the nominal grasp
        weld_id = plant.AddWeldConstraint(hand, X_HT, cube, RigidTransform())
    # friction of the robot's own geometry: the URDF gives none, Drake's default is 1
    plant.Finalize()
    _filter_base_on_table(plant, scene_graph, robot, obstacle_bodies)
    if cfg.grasp == "friction":
        from pydrake.geometry import RoleAssign

        for name in ("panda_leftfinger", "panda_rightfinger"):
            for g in plant.GetCollisionGeometriesForBody(plant.GetBodyByName(name, robot)):
                scene_graph.AssignRole(
                    plant.get_source_id(), g, _proximity(cfg.friction, "rigid"), RoleAssign.kReplace
                )

    fingers = builder.AddSystem(finger_controller(cfg.finger_force))
    mux = builder.AddSystem(Multiplexer([7, 2]))
    mux.set_name("actuation_mux")
    state = plant.get_state_output_port(robot)
    builder.Connect(state, fingers.get_input_port(0))
    builder.Connect(fingers.get_output_port(0), mux.get_input_port(1))
    reference = controller = None
    if external_arm:
        builder.ExportInput(mux.get_input_port(0), "arm_torque")
        builder.ExportInput(fingers.get_input_port(1), "hand_reference")
    else:
        reference = builder.AddSystem(PathReference(cfg.control_period))
        reference.set_name("reference")
        controller = builder.AddSystem(
            CartesianImpedanceController(plant, robot, cfg.impedance, cfg.control_period)
        )
        controller.set_name("impedance_controller")
        builder.Connect(state, controller.get_input_port(0))
        builder.Connect(reference.get_output_port(0), controller.get_input_port(1))
        builder.Connect(reference.get_output_port(0), fingers.get_input_port(1))
        builder.Connect(controller.get_output_port(0), mux.get_input_port(0))
    builder.Connect(mux.get_output_port(0), plant.get_actuation_input_port(robot))
    visualizer = None
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role

        visualizer = MeshcatVisualizer.AddToBuilder(
            builder,
            scene_graph,
            meshcat,
            MeshcatVisualizerParams(role=Role.kIllustration, publish_period=1 / 30),
        )
    diagram = builder.Build()
    diagram.set_name("franka_pick_place")
    return SimDiagram(
        diagram,
        plant,
        scene_graph,
        robot,
        cube,
        controller,
        fingers,
        reference,
        task,
        cfg,
        obstacle_bodies,
        weld_id,
        meshcat,
        visualizer,
    )


def rgba(colour: tuple[float, float, float, float]) -> _Rgba:
    return _Rgba(*colour)


def tool_rotation(task: FrankaTask) -> RotationMatrix:
    return RotationMatrix(np.asarray(task.R_WT, dtype=float))
