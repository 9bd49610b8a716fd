"""The FMI glue shared by every taylor-npc FMU (written once, used by all adapters).

An adapter subclasses :class:`NpcSlave`, declares its variables with
:meth:`NpcSlave.parameter`, :meth:`NpcSlave.input` and :meth:`NpcSlave.output`, and
implements these hooks, which delegate to the :mod:`taylor_npc` core:

``configure()``
    build the core objects from the current parameter values (the core validates them
    and raises a ``ValueError`` that names the offending parameter);
``advance(t, dt)``
    advance the core over one communication step and write the outputs;
``get_core_state()`` / ``set_core_state(state)``
    the discrete or continuous state the variables do not carry, as JSON-able data;
``refresh_outputs()`` (adapters with direct feedthrough)
    recompute the outputs from the inputs now set, without changing any state; it is
    called lazily by an output getter after an input changed or the state moved.

Errors: the FMUs run on the project's FMI 2.0 glue (``native/src/fmi2.c``, the same as the
native twins'), which holds every FMI rule: the call order, the checks of every value a
master sets against this declaration (type, causality, variability, ``min``/``max``, an
exclusive minimum and integer-ness from :class:`UnitReal`'s tool annotation, a finite
input at ``fmi2DoStep``), the bound on the samples of one step
(:attr:`NpcSlave.SAMPLE_PERIOD`), the FMU state. Its Python bridge
(``fmu_src/export/python_bridge.c``) turns a Python exception escaping any call into
``fmi2Error`` with the exception's message logged (``fmi2Fatal`` only for
``SystemExit``/``KeyboardInterrupt``). So this module raises only what the core decides:
an :class:`NpcFmuError` (or the core's ``ParameterError``) whose message names the
variable. Every refusal leaves the instance as it was: a parameter changed after
initialisation is validated at once (and restored if the core refuses it), and a failed
step leaves the state and the time where they were. An invalid parameter set during
initialisation makes ``fmi2ExitInitializationMode`` return ``fmi2Error``; the master may
correct it and call it again.
"""

import copy
import math
import os
from typing import Any, ClassVar, Dict, List, Optional
from xml.etree.ElementTree import Element, SubElement

import numpy
import taylor_npc
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

_CORE_STATE_KEY = "__core_state__"
#: The ``name`` of this project's tool annotations in a model description, read by the
#: FMI glue's table generator (``taylor_npc.fmi.declaration.TOOL``).
TOOL = "taylor-npc"
_INPUT, _TUNABLE, _FIXED = range(3)

#: SI base-unit exponents of every unit an adapter may use (FMI 2.0 ``<BaseUnit>``).
UNITS: Dict[str, Dict[str, int]] = {
    "s": {"s": 1},
    "1/s": {"s": -1},
    "1/s2": {"s": -2},
    "1/s3": {"s": -3},
    "1/m": {"m": -1},
    "1/m2": {"m": -2},
    "kg": {"kg": 1},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "kg.m2": {"kg": 1, "m": 2},
    "m/s2": {"m": 1, "s": -2},
}

#: Display units a tool offers besides the unit itself (FMI 2.0 ``<DisplayUnit>``):
#: unit -> (display unit, factor), value_display = factor * value.
DISPLAY_UNITS: Dict[str, tuple] = {
    "rad": ("deg", 180.0 / math.pi),
    "rad/s": ("deg/s", 180.0 / math.pi),
    "rad/s2": ("deg/s2", 180.0 / math.pi),
}

#: The ``<SimpleType>`` of every variable with this unit: unit -> (type name, quantity);
#: a type's ``displayUnit`` is :data:`DISPLAY_UNITS`' entry for its unit, if any.
TYPES: Dict[str, tuple] = {
    "rad": ("Angle", "Angle"),
    "rad/s": ("AngularVelocity", "AngularVelocity"),
    "rad/s2": ("AngularAcceleration", "AngularAcceleration"),
    "N.m": ("Torque", "Torque"),
    "m": ("Length", "Length"),
    "m/s": ("Velocity", "Velocity"),
    "m/s2": ("Acceleration", "Acceleration"),
    "kg": ("Mass", "Mass"),
    "kg.m2": ("Inertia", "MomentOfInertia"),
    "s": ("Time", "Time"),
    "1/s": ("Rate", "Frequency"),
    "N.m.s/rad": ("RotationalDamping", "RotationalDampingConstant"),
}


def _range_text(lo: Optional[float], hi: Optional[float]) -> str:
    if hi is None:
        return f">= {lo:g}"
    if lo is None:
        return f"<= {hi:g}"
    return f"{lo:g} .. {hi:g}"


class NpcFmuError(ValueError):
    """A value the FMU cannot use; the message names the variable."""


class UnitReal(Real):
    """A pythonfmu ``Real`` that also writes the ``unit`` attribute.

    Parameters
    ----------
    name : str
        Variable name.
    unit : str or None
        Unit name; ``build_fmu.py`` adds the matching ``<UnitDefinitions>`` entry.
    **kwargs
        Passed to :class:`pythonfmu.Real`.
    """

    def __init__(self, name: str, unit: Optional[str] = None, min: Optional[float] = None,
                 max: Optional[float] = None, open_min: bool = False, integer: bool = False,
                 **kwargs: Any):
        super().__init__(name, **kwargs)
        self.unit = unit
        self.min = None if min is None else float(min)
        self.max = None if max is None else float(max)
        #: Whether ``min`` is an open bound (the value must be > min; FMI's is inclusive).
        self.open_min = bool(open_min)
        #: Whether the value must be an integer (a Real holding a count).
        self.integer = bool(integer)
        #: The ``<SimpleType>`` of :data:`TYPES` the unit maps to (None: no type).
        self.declared_type = TYPES[unit][0] if unit in TYPES else None

    def to_xml(self):  # noqa: D102 - see pythonfmu.Real.to_xml
        node = super().to_xml()
        real = node.find("Real")
        start = real.attrib.pop("start", None)  # FMI 2.0 attribute order: start after min/max
        if self.declared_type:
            real.set("declaredType", self.declared_type)
        if self.unit:
            real.set("unit", self.unit)
        if self.min is not None:
            real.set("min", f"{self.min:.16g}")
        if self.max is not None:
            real.set("max", f"{self.max:.16g}")
        if start is not None:
            real.set("start", start)
        if self.open_min or self.integer:
            # What FMI 2.0 cannot say, for the glue's checks (taylor_npc.fmi.declaration).
            tool = SubElement(SubElement(node, "Annotations"), "Tool", name=TOOL)
            SubElement(tool, "Range", {k: "true" for k, on in (
                ("minExclusive", self.open_min), ("integer", self.integer)) if on})
        return node


class NpcSlave(Fmi2Slave):
    """Base class of the taylor-npc adapters.

    Attributes
    ----------
    DIRECT_FEEDTHROUGH : bool
        Whether the outputs depend directly on the inputs at the same communication
        point; ``build_fmu.py`` writes the outputs' ``dependencies`` from it.
    SAMPLE_PERIOD : str or None
        The fixed parameter that is the model's sample period, if it has one: one
        ``fmi2DoStep`` may then span at most :attr:`MAX_SAMPLES_PER_STEP` of them (the
        glue refuses a longer step, so every call does bounded work). Written into the
        model description as a tool annotation.
    """

    DIRECT_FEEDTHROUGH: ClassVar[bool] = False
    SAMPLE_PERIOD: ClassVar[Optional[str]] = None
    MAX_SAMPLES_PER_STEP: ClassVar[int] = 100_000
    #: ``discrete`` for the outputs of a sampled controller (zero-order hold: they change
    #: only at sample instants, which are communication points; FMI 2.0 section 2.2.7 and
    #: docs/fmus.md), ``continuous`` otherwise.
    OUTPUT_VARIABILITY: ClassVar[Fmi2Variability] = Fmi2Variability.continuous
    author = "taylor-npc"
    license = "MIT"
    version = "0.1.0"

    def __init__(self, **kwargs: Any):
        super().__init__(**kwargs)
        self._parameter_names: List[str] = []
        self._input_names: List[str] = []
        self._output_names: List[str] = []
        self._flag_names: List[str] = []
        self._configured = False
        self._stale = True
        self._started = False  # initial outputs computed (end of initialisation)
        self._access = None
        self.start_time = 0.0
        # Where the embedded interpreter found its packages: the first thing to read
        # when an FMU misbehaves on another machine (README, "What a target needs").
        self.log(f"taylor_npc from {os.path.dirname(taylor_npc.__file__)}; numpy "
                 f"{numpy.__version__} from {os.path.dirname(numpy.__file__)}",
                 Fmi2Status.ok, "logAll")

    # ----------------------------------------------------------------- declarations
    def parameter(self, name: str, start: float, unit: Optional[str], description: str,
                  variability: Fmi2Variability = Fmi2Variability.tunable, *,
                  min: Optional[float] = None, max: Optional[float] = None,
                  above: Optional[float] = None, integer: bool = False) -> None:
        """Declare a Real parameter stored as attribute ``name``.

        Parameters
        ----------
        name : str
            The paper's symbol, e.g. ``"h"`` or ``"Q1_11"``.
        start : float
            The paper's value.
        unit : str or None
            Unit name (``None`` for dimensionless).
        description : str
            What it is, with the equation it enters.
        variability : pythonfmu.Fmi2Variability
            ``tunable`` (default) or ``fixed``.
        min, max : float, optional
            Inclusive range the core requires (FMI 2.0 ``min``/``max``).
        above : float, optional
            Open lower bound (the value must be > ``above``): written as the inclusive
            ``min`` FMI knows plus the tool annotation ``minExclusive``, with "> above;
            above itself is refused" added to the description.
        integer : bool
            The value must be an integer (tool annotation ``integer``).

        The FMU's glue refuses a value outside the range (or not an integer) at
        ``fmi2ExitInitializationMode``, or when it is set after initialisation, with the
        core's wording, before the core sees it.
        """
        if above is not None:
            if min is not None:
                raise ValueError(f"{name}: give min or above, not both")
            min = above
            description = f"{description} (> {above:g}; {above:g} itself is refused)"
        elif min is not None or max is not None:
            description = f"{description} (range {_range_text(min, max)})"
        setattr(self, name, float(start))
        self._parameter_names.append(name)
        self.register_variable(UnitReal(
            name, unit=unit, min=min, max=max, open_min=above is not None, integer=integer,
            causality=Fmi2Causality.parameter,
            variability=variability, description=description,
            setter=self._parameter_setter(name)))

    def flag(self, name: str, start: bool, description: str) -> None:
        """Declare a Boolean (fixed) parameter stored as attribute ``name``."""
        setattr(self, name, bool(start))
        self._flag_names.append(name)
        self.register_variable(Boolean(
            name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
            description=description, setter=self._parameter_setter(name)))

    def input(self, name: str, start: float, unit: Optional[str], description: str) -> None:
        """Declare a continuous Real input stored as attribute ``name``."""
        setattr(self, name, float(start))
        self._input_names.append(name)

        def setter(value: float) -> None:
            setattr(self, name, value)
            self._stale = True

        self.register_variable(UnitReal(
            name, unit=unit, causality=Fmi2Causality.input,
            variability=Fmi2Variability.continuous, description=description, setter=setter))

    # -- declarations shared by every controller of one plant (ours and the peers') --------
    def declare_arm_model(self) -> None:
        """The model the arm controller knows (Table 1), and its observer's start."""
        from taylor_npc.control.arm_model import ArmParameters

        m = ArmParameters()
        p, fixed = self.parameter, Fmi2Variability.fixed
        p("m1", m.m1, "kg", "Model (Table 1): mass of link 1", above=0)
        p("m2", m.m2, "kg", "Model (Table 1): mass of link 2", above=0)
        p("l1", m.l1, "m", "Model (Table 1): length of link 1", above=0)
        p("l2", m.l2, "m", "Model (Table 1): length of link 2", above=0)
        p("lc1", m.lc1, "m", "Model (Table 1): centre of mass of link 1", above=0)
        p("lc2", m.lc2, "m", "Model (Table 1): centre of mass of link 2", min=0)
        p("I1", m.I1, "kg.m2", "Model (Table 1): inertia of link 1", min=0)
        p("I2", m.I2, "kg.m2", "Model (Table 1): inertia of link 2", min=0)
        p("g", m.g, "m/s2", "Model: gravity", above=0)
        p("q_hat0_1", 0.0, "rad", "Observer initial estimate of q1 (paper: 0)", fixed)
        p("q_hat0_2", 0.0, "rad", "Observer initial estimate of q2 (paper: 0)", fixed)
        p("q_dot_hat0_1", 0.0, "rad/s", "Observer initial estimate of q_dot1 (paper: 0)", fixed)
        p("q_dot_hat0_2", 0.0, "rad/s", "Observer initial estimate of q_dot2 (paper: 0)", fixed)

    def arm_model(self):
        """:class:`taylor_npc.control.arm_model.ArmParameters` from :meth:`declare_arm_model`'s values."""
        from taylor_npc.control.arm_model import ArmParameters

        return ArmParameters(m1=self.m1, m2=self.m2, l1=self.l1, l2=self.l2, lc1=self.lc1,
                             lc2=self.lc2, I1=self.I1, I2=self.I2, g=self.g)

    def observer_start(self) -> tuple:
        return (self.q_hat0_1, self.q_hat0_2, self.q_dot_hat0_1, self.q_dot_hat0_2)

    def declare_arm_controller_io(self, law: str, e0: str) -> None:
        """Inputs and outputs of every arm controller FMU; ``law`` and ``e0`` describe them."""
        i = self.input
        i("q1", 0.0, "rad", "Measured joint position q1")
        i("q2", 0.0, "rad", "Measured joint position q2")
        i("q_dot1", 0.0, "rad/s", "Measured joint velocity q_dot1 (used without observer)")
        i("q_dot2", 0.0, "rad/s", "Measured joint velocity q_dot2 (used without observer)")
        i("q_ref1", 0.0, "rad", "Reference q_ref1")
        i("q_ref2", 0.0, "rad", "Reference q_ref2")
        i("q_dot_ref1", 0.0, "rad/s", "Reference velocity q_dot_ref1")
        i("q_dot_ref2", 0.0, "rad/s", "Reference velocity q_dot_ref2")
        i("q_ddot_ref1", 0.0, "rad/s2", "Reference acceleration q_ddot_ref1")
        i("q_ddot_ref2", 0.0, "rad/s2", "Reference acceleration q_ddot_ref2")
        o = self.output
        o("tau1", "N.m", f"Joint torque tau1, {law}, held over the sample period")
        o("tau2", "N.m", f"Joint torque tau2, {law}, held over the sample period")
        o("q_hat1", "rad", "State the law used: estimate of q1 (or the measurement)")
        o("q_hat2", "rad", "State the law used: estimate of q2 (or the measurement)")
        o("q_dot_hat1", "rad/s", "State the law used: estimate of q_dot1 (or the measurement)")
        o("q_dot_hat2", "rad/s", "State the law used: estimate of q_dot2 (or the measurement)")
        o("e1_1", "rad", "Position tracking error e1 = q_hat - q_ref, joint 1")
        o("e1_2", "rad", "Position tracking error e1 = q_hat - q_ref, joint 2")
        o("e2_1", "rad/s", "Velocity tracking error e2 = q_dot_hat - q_dot_ref, joint 1")
        o("e2_2", "rad/s", "Velocity tracking error e2 = q_dot_hat - q_dot_ref, joint 2")
        o("e0_1", None, f"{e0}, joint 1 (rad s)")
        o("e0_2", None, f"{e0}, joint 2 (rad s)")

    def declare_unicycle_controller_io(self, law: str) -> None:
        """Inputs and outputs of every unicycle controller FMU."""
        i = self.input
        i("x", 0.0, "m", "Measured position x")
        i("y", 0.0, "m", "Measured position y")
        i("theta", 0.0, "rad", "Measured heading theta")
        i("x_ref", 0.0, "m", "Reference position x_ref")
        i("y_ref", 0.0, "m", "Reference position y_ref")
        i("theta_ref", 0.0, "rad", "Reference heading theta_ref")
        i("x_dot_ref", 0.0, "m/s", "Reference velocity x_dot_ref")
        i("y_dot_ref", 0.0, "m/s", "Reference velocity y_dot_ref")
        i("theta_dot_ref", 0.0, "rad/s", "Reference angular velocity theta_dot_ref")
        o = self.output
        o("v", "m/s", f"Linear speed v, {law}, held over the sample period")
        o("w", "rad/s", f"Angular speed w, {law}, held over the sample period")
        o("e_x", "m", "Tracking error x - x_ref")
        o("e_y", "m", "Tracking error y - y_ref")
        o("e_theta", "rad", "Tracking error theta - theta_ref (raw)")

    def output(self, name: str, unit: Optional[str], description: str) -> None:
        """Declare a Real output (:attr:`OUTPUT_VARIABILITY`) stored as attribute ``name``.

        With :attr:`DIRECT_FEEDTHROUGH` its getter first calls
        :meth:`refresh_outputs` if an input or the state changed since the last call;
        without, in initialisation mode, it first computes the initial outputs
        from the parameters set so far (see :meth:`_ensure_configured`).
        """
        setattr(self, name, 0.0)
        self._output_names.append(name)
        if self.DIRECT_FEEDTHROUGH:
            def getter() -> float:
                if self._stale:
                    self._refresh()
                return getattr(self, name)
        else:
            def getter() -> float:
                if not self._started:  # initialisation mode: see _ensure_configured
                    self._initial_preview()
                return getattr(self, name)
        self.register_variable(UnitReal(
            name, unit=unit, causality=Fmi2Causality.output,
            variability=self.OUTPUT_VARIABILITY, description=description, getter=getter))

    def _refresh(self) -> None:
        self._ensure_configured()
        self.refresh_outputs()
        self._stale = False

    def _parameter_setter(self, name: str):
        def setter(value: Any) -> None:
            setattr(self, name, value)
            self._configured = False
        return setter

    # ------------------------------------------------------ model description
    def to_xml(self, model_options: Optional[Dict[str, str]] = None) -> Element:
        """Model description with units, output dependencies and InitialUnknowns.

        Stock pythonfmu lists the outputs without ``dependencies`` (read by a master
        as "depends on every input", i.e. an algebraic loop through every plant) and
        writes no ``<InitialUnknowns>``. Here the outputs depend on all inputs if
        :attr:`DIRECT_FEEDTHROUGH` and on none otherwise (``dependencies=""``); the
        initial values of the outputs depend on the parameters (and the inputs, with
        feedthrough).
        """
        root = super().to_xml({} if model_options is None else model_options)
        index = {sv.get("name"): i + 1 for i, sv in enumerate(root.find("ModelVariables"))}
        inputs = sorted(index[n] for n in self._input_names)
        knowns = sorted(index[n] for n in self._parameter_names + self._flag_names)
        if self.DIRECT_FEEDTHROUGH:
            knowns = sorted(knowns + inputs)
        output_dependencies = " ".join(map(str, inputs)) if self.DIRECT_FEEDTHROUGH else ""
        outputs = sorted(index[n] for n in self._output_names)

        root.remove(root.find("ModelStructure"))
        structure = SubElement(root, "ModelStructure")
        if outputs:
            node = SubElement(structure, "Outputs")
            for i in outputs:
                SubElement(node, "Unknown", index=str(i), dependencies=output_dependencies)
            node = SubElement(structure, "InitialUnknowns")
            for i in outputs:
                SubElement(node, "Unknown", index=str(i),
                           dependencies=" ".join(map(str, knowns)))

        used = sorted({v.unit for v in self.vars.values()
                       if isinstance(v, UnitReal) and v.unit})
        position = list(root).index(root.find("CoSimulation")) + 1
        if used:
            units = Element("UnitDefinitions")
            for name in used:
                unit = SubElement(units, "Unit", name=name)
                SubElement(unit, "BaseUnit", {k: str(e) for k, e in UNITS[name].items()})
                if name in DISPLAY_UNITS:
                    display, factor = DISPLAY_UNITS[name]
                    SubElement(unit, "DisplayUnit", name=display, factor=f"{factor:.17g}")
            root.insert(position, units)
            position += 1
        types = sorted({v.unit for v in self.vars.values()
                        if isinstance(v, UnitReal) and v.declared_type},
                       key=lambda u: TYPES[u][0])
        if types:
            node = Element("TypeDefinitions")
            for unit in types:
                type_name, quantity = TYPES[unit]
                simple = SubElement(node, "SimpleType", name=type_name)
                attrs = {"quantity": quantity, "unit": unit}
                if unit in DISPLAY_UNITS:
                    attrs["displayUnit"] = DISPLAY_UNITS[unit][0]
                SubElement(simple, "Real", attrs)
            root.insert(position, node)
        if self.SAMPLE_PERIOD is not None:
            # FMI 2.0 order: VendorAnnotations come right before ModelVariables.
            vendor = Element("VendorAnnotations")
            SubElement(SubElement(vendor, "Tool", name=TOOL), "Step",
                       samplePeriod=self.SAMPLE_PERIOD,
                       maxSamplesPerStep=str(self.MAX_SAMPLES_PER_STEP))
            root.insert(list(root).index(root.find("ModelVariables")), vendor)
        return root

    # ------------------------------------------------------------ adapter hooks
    def configure(self) -> None:
        """Build the core objects from the parameters; raise ``ValueError`` if invalid."""
        raise NotImplementedError

    def advance(self, current_time: float, step_size: float) -> None:
        """Advance the core over ``[current_time, current_time + step_size]``."""
        raise NotImplementedError

    def get_core_state(self) -> Any:
        """Return the core state the variables do not carry, as JSON-able data."""
        return None

    def set_core_state(self, state: Any) -> None:
        """Restore what :meth:`get_core_state` returned."""

    def initial_outputs(self) -> None:
        """Set the outputs at the start time (after ``configure``); default: nothing."""

    def refresh_outputs(self) -> None:
        """Recompute feedthrough outputs from the current inputs; default: nothing."""

    # ------------------------------------------------------- FMI entry points
    def _ensure_configured(self) -> None:
        """Configure from the current parameters if one changed.

        In initialisation mode this also sets the outputs at the start time: FMI 2.0
        lets a master read outputs there (the ``InitialUnknowns``, which depend on
        the parameters), and a master that propagates initial values only in
        initialisation mode (libcosim) would otherwise see 0.0, not, e.g., the
        plant's initial state.
        """
        if not self._configured:
            self.configure()
            self._configured = True
            self._stale = True
            if not self._started:
                self.initial_outputs()

    def check_ranges(self) -> None:
        """Refuse a parameter outside its declared range, in-process.

        The FMU does not call this: its glue (``native/src/fmi2.c``, ``check_value``)
        checks the same declaration, read from the model description, before the slave
        sees a value. This is the declaration's own view of what it excludes, for
        in-process callers and the tests of the declaration.

        Raises
        ------
        NpcFmuError
            Naming the first parameter out of range, its value and its range.
        """
        for var in self.vars.values():
            if not isinstance(var, UnitReal) or var.causality != Fmi2Causality.parameter:
                continue
            low, high = var.min, var.max
            if low is None and high is None:
                continue
            value = getattr(self, var.name)
            below = low is not None and not (value > low if var.open_min else value >= low)
            if below or (high is not None and not value <= high):
                bound = " and ".join(
                    ([f"> {low:g}" if var.open_min else f">= {low:g}"] if low is not None else [])
                    + ([f"<= {high:g}"] if high is not None else []))
                raise NpcFmuError(f"{var.name} must be a finite number {bound}, got {value!r}")

    def _initial_preview(self) -> None:
        self._ensure_configured()

    def setup_experiment(self, start_time: float, stop_time: Optional[float] = None,
                         tolerance: Optional[float] = None) -> None:
        """Record the start time (the controllers' sample grid starts there)."""
        self.start_time = float(start_time)

    def exit_initialization_mode(self) -> None:
        """Validate the parameters and compute the initial outputs.

        An invalid parameter raises (``fmi2Error``); the instance stays in initialisation
        mode, so the master can correct the value and call it again. Inputs are not
        checked here: a master may set them only after initialisation.
        """
        self._ensure_configured()
        self.initial_outputs()
        self._started = True

    def do_step(self, current_time: float, step_size: float) -> bool:
        """Advance one communication step; raise (``fmi2Error``) on any error.

        In an FMU the glue has checked the call (the step size, the time, the inputs);
        the step size is checked again here only because an in-process caller could
        otherwise spin a sampled controller's loop forever.
        """
        if not (step_size > 0.0 and math.isfinite(step_size)):
            raise NpcFmuError(f"communication step size {step_size!r} must be finite and > 0")
        if not math.isfinite(current_time):
            raise NpcFmuError(f"communication point {current_time!r} is not finite")
        self._ensure_configured()
        if not self._started:  # in-process use without exit_initialization_mode
            self.initial_outputs()
            self._started = True
        self.advance(current_time, step_size)
        self._stale = True
        return True

    def _real_access(self):
        """``(setters, getters)`` of the Real variables by value reference.

        Built on first use (after every variable is registered). pythonfmu's generic
        ``set_real``/``get_real`` run an ABC ``isinstance`` and a closure per value,
        which costs as much as the controller's law; here ``setters[vr]`` is
        ``(attribute, kind)`` and the value is stored directly.
        """
        if self._access is None:
            setters, getters = {}, {}
            for vr, var in self.vars.items():
                if not isinstance(var, Real):
                    continue
                getters[vr] = var.getter
                if var.causality == Fmi2Causality.input:
                    setters[vr] = (var.name, _INPUT)
                elif var.causality == Fmi2Causality.parameter:
                    fixed = var.variability == Fmi2Variability.fixed
                    setters[vr] = (var.name, _FIXED if fixed else _TUNABLE)
            self._access = (setters, getters)
        return self._access

    def _describe(self, vr: Any) -> str:
        var = self.vars.get(vr) if isinstance(vr, int) else None
        if var is None:
            return f"valueReference {vr!r} is not a variable of {type(self).__name__}"
        return f"{var.name} (valueReference {vr}, {type(var).__name__.replace('Unit', '')} " \
               f"{var.causality.name})"

    def _refuse(self, vr: Any, expected: str, why: str = "") -> None:
        var = self.vars.get(vr) if isinstance(vr, int) else None
        if var is None:
            raise NpcFmuError(self._describe(vr))
        raise NpcFmuError(f"{var.name} (valueReference {vr}) {why or f'is not a {expected}'}")

    @staticmethod
    def _refuse_fixed(name: str) -> None:
        """An in-process caller changed a fixed parameter (``Ts``) after initialisation.

        In an FMU the glue refuses this first (its rule and message are the ones a
        master sees); the slave refuses it too because a sample grid rebuilt mid-run
        from any value (a ``Ts`` of 1e-300) would spin the in-process caller's step.
        """
        raise NpcFmuError(f"{name} is a fixed parameter: it cannot be changed after "
                          "initialisation")

    def _set_parameters(self, names: List[str], values: List[Any]) -> None:
        """Store parameter values; after initialisation validate them at once.

        A value the core refuses is restored and the call raises, so a refused
        ``fmi2SetReal`` leaves every variable as it was.
        """
        before = [getattr(self, n) for n in names]
        for name, value in zip(names, values):
            setattr(self, name, value)
        self._configured = False
        if self._started:
            try:
                self._ensure_configured()
            except Exception:
                for name, value in zip(names, before):
                    setattr(self, name, value)
                self._configured = False
                self._ensure_configured()
                raise

    def set_real(self, vrs: List[int], values: List[float]) -> None:
        """``fmi2SetReal``: inputs and parameters (the glue decided that they may be set).

        For in-process callers, before any value is stored: a reference that is not a
        Real input or parameter raises, and so does a fixed parameter after
        initialisation. A parameter the core refuses after initialisation is restored
        and raises.
        """
        setters = self._real_access()[0]
        try:
            entries = [setters[vr] for vr in vrs]
        except (KeyError, TypeError):
            entries = None
        if entries is not None and all(kind == _INPUT for _, kind in entries):
            state = self.__dict__  # the common call: inputs only, stored directly
            for (name, _), value in zip(entries, values):
                state[name] = value
            self._stale = True
            return
        entries = []
        for vr in vrs:
            entry = setters.get(vr) if isinstance(vr, int) else None
            if entry is None:
                self._refuse(vr, "Real input or parameter",
                             "is not a settable Real variable (an output, or not a Real)")
            if entry[1] == _FIXED and self._started:  # see _refuse_fixed
                self._refuse_fixed(entry[0])
            entries.append(entry)
        params, param_values = [], []
        for (name, kind), value in zip(entries, values):
            if kind == _INPUT:
                setattr(self, name, value)
                self._stale = True
            else:
                params.append(name)
                param_values.append(value)
        if params:
            self._set_parameters(params, param_values)

    def get_real(self, vrs: List[int]) -> List[float]:
        """``fmi2GetReal``; an unknown reference or a non-Real variable raises."""
        getters = self._real_access()[1]
        try:
            return [getters[vr]() for vr in vrs]
        except KeyError:
            bad = next(vr for vr in vrs if vr not in getters)
            self._refuse(bad, "Real variable")
            raise

    def set_boolean(self, vrs: List[int], values: List[bool]) -> None:
        """``fmi2SetBoolean``: the flags, as :meth:`set_real`."""
        names = []
        for vr in vrs:
            var = self.vars.get(vr)
            if not isinstance(var, Boolean) or var.causality != Fmi2Causality.parameter:
                self._refuse(vr, "Boolean parameter")
            if self._started and var.variability == Fmi2Variability.fixed:
                self._refuse_fixed(var.name)
            names.append(var.name)
        self._set_parameters(names, [bool(v) for v in values])

    def get_boolean(self, vrs: List[int]) -> List[bool]:  # noqa: D102
        for vr in vrs:
            if not isinstance(self.vars.get(vr), Boolean):
                self._refuse(vr, "Boolean variable")
        return super().get_boolean(vrs)

    def set_integer(self, vrs, values):  # noqa: D102
        for vr in vrs:
            self._refuse(vr, "Integer variable (this FMU has none)")

    def get_integer(self, vrs):  # noqa: D102
        for vr in vrs:
            self._refuse(vr, "Integer variable (this FMU has none)")
        return []

    def set_string(self, vrs, values):  # noqa: D102
        for vr in vrs:
            self._refuse(vr, "String variable (this FMU has none)")

    def get_string(self, vrs):  # noqa: D102
        for vr in vrs:
            self._refuse(vr, "String variable (this FMU has none)")
        return []

    # ------------------------------------------------------------- FMU state
    def _get_fmu_state(self) -> Dict[str, Any]:
        """Snapshot for ``fmi2GetFMUstate``: every variable plus the core state."""
        state = super()._get_fmu_state()
        state[_CORE_STATE_KEY] = copy.deepcopy(
            self.get_core_state() if self._configured else None)
        state["__started__"] = self._started
        return state

    def _set_fmu_state(self, state: Dict[str, Any]) -> None:
        """Restore a snapshot from :meth:`_get_fmu_state` (or its deserialised copy).

        A state that does not fit (another FMU's, damaged) raises and the instance
        keeps its current state.
        """
        if not isinstance(state, dict):
            raise NpcFmuError("the FMU state is not a state of this FMU")
        state = dict(state)
        core_state = state.pop(_CORE_STATE_KEY, None)
        started = state.pop("__started__", self._started)
        names = {v.name for v in self.vars.values()}
        unknown = sorted(k for k in state if k not in names)
        if unknown or names - set(state):
            raise NpcFmuError(f"the FMU state is not a state of this FMU (variables "
                              f"{(unknown or sorted(names - set(state)))[:3]} do not match)")
        current = super()._get_fmu_state()
        current_core = copy.deepcopy(self.get_core_state()) if self._configured else None
        current_started = self._started
        try:
            super()._set_fmu_state(state)
            self._configured = False
            self._started = started
            if core_state is not None:
                self._ensure_configured()
                self.set_core_state(copy.deepcopy(core_state))
            self._stale = True
        except Exception:
            super()._set_fmu_state(current)
            self._configured = False
            self._started = current_started
            if current_core is not None:
                self._ensure_configured()
                self.set_core_state(current_core)
            self._stale = True
            raise


#: Relative to Ts: communication points this close to k Ts are sample instants; wide enough
#: for a master's time accumulated as t += dt over 1e6 steps, far below any real step.
SAMPLE_TOLERANCE = 1e-6


class SampledSlave(NpcSlave):
    """A controller sampled at ``t_k = t_start + k Ts`` (zero-order hold between samples).

    Subclasses create ``self._controller`` (a core sampled controller with ``reset``,
    ``get_state``, ``set_state`` and ``Ts``) in :meth:`configure` and implement
    :meth:`refresh_outputs` and :meth:`advance` with :meth:`at_sample` and
    :meth:`sample_end`; the sample counter, the time and the FMU state live here.
    """

    DIRECT_FEEDTHROUGH = True
    OUTPUT_VARIABILITY = Fmi2Variability.discrete
    SAMPLE_PERIOD = "Ts"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._controller = None
        self._k_next = 0  # index of the next sample
        self._time = 0.0  # current communication point

    def initial_outputs(self) -> None:
        self._controller.reset()
        self._k_next = 0
        self._time = self.start_time

    def at_sample(self) -> bool:
        """Whether the current communication point is the next sample instant."""
        Ts = self._controller.Ts
        return abs(self._time - (self.start_time + self._k_next * Ts)) <= SAMPLE_TOLERANCE * Ts

    def sample_end(self, current_time: float, step_size: float) -> float:
        """Samples ``k`` with ``t_start + k Ts`` below this are taken in the step."""
        return current_time + step_size - SAMPLE_TOLERANCE * self._controller.Ts

    def get_core_state(self):
        return {"controller": self._controller.get_state(), "k_next": self._k_next,
                "time": self._time}

    def set_core_state(self, state) -> None:
        self._controller.set_state(state["controller"])
        self._k_next = state["k_next"]
        self._time = state["time"]
