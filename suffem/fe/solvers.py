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


def configure(solver, prefix: str, options: dict) -> None:
    """``solver.setFromOptions()`` (a KSP, PC or SNES) with ``options`` under ``prefix``, where
    the database does not already hold a value; the options are taken out afterwards."""
    database = PETSc.Options()
    added = []
    for key, value in options.items():
        name = prefix + key
        if database.hasName(name):  # the command line or PETSC_OPTIONS: the user's word wins
            continue
        database.setValue(name, option_text(value))
        added.append(name)
    try:
        solver.setFromOptions()
    finally:
        for name in added:
            database.delValue(name)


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
