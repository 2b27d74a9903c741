"""The solver layer: every linear solve of the FE layer is a PETSc KSP under a named options
prefix, configured by an option dictionary, as ``dolfinx.fem.petsc`` configures its solvers.

Each block has its prefix (PREFIXES): the pressure (``suffem_flow_``), the fines' transport
(``suffem_transport_``) and the skeleton's Newton corrections (``suffem_mech_``). What a block
gets, in rising precedence:

1. its defaults, chosen for the problem (the block's module says why);
2. a scene's ``[solver.petsc.<block>]`` table (option names without the prefix and the dash);
3. PETSc's own database, which holds the command line (``suffem run SCENE -suffem_mech_ksp_monitor
   -log_view``, read by petsc4py.init in suffem.cli) and the PETSC_OPTIONS variable.

The options of 1 and 2 are put into the database under the prefix, applied by setFromOptions
and taken out again, so the database holds afterwards only what the user gave, and two models in
one process do not see each other's options. A flag option (``ksp_monitor``, ``ksp_view``)
takes the empty string as its value.
"""
from petsc4py import PETSc

PREFIXES = {"flow": "suffem_flow_", "transport": "suffem_transport_", "mechanics": "suffem_mech_"}


def option_text(value) -> str:
    """A scene's option value as PETSc reads it: true/false, numbers as Python writes them."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def insert_options(options: dict, prefix: str = "") -> list:
    """Put ``options`` into PETSc's database under ``prefix`` where it holds no value yet (what
    the command line or PETSC_OPTIONS gave stays: the user's word wins); the names put in."""
    database, added = PETSc.Options(), []
    for key, value in options.items():
        name = prefix + key
        if not database.hasName(name):
            database.setValue(name, option_text(value))
            added.append(name)
    return added


def remove_options(names) -> None:
    """Take ``names`` (from insert_options) out of PETSc's database again."""
    database = PETSc.Options()
    for name in names:
        database.delValue(name)


def configure(solver, prefix: str, options: dict) -> None:
    """``solver.setFromOptions()`` (a KSP, PC or SNES) with ``options`` under ``prefix`` where
    the database holds none; they are taken out again afterwards."""
    added = insert_options(options, prefix)
    try:
        solver.setFromOptions()
    finally:
        remove_options(added)


def create_ksp(comm, block: str, defaults: dict, options: dict | None = None, operator=None):
    """A KSP of ``block`` (a key of PREFIXES) on ``comm``: ``defaults`` updated by ``options``
    (a scene's table), the database above both."""
    prefix = PREFIXES[block]
    ksp = PETSc.KSP().create(comm)
    ksp.setOptionsPrefix(prefix)
    if operator is not None:
        ksp.setOperators(operator)
    configure(ksp, prefix, {**defaults, **(options or {})})
    return ksp
