"""The built-in scenario files (TOML, SPEC section 4), each an entry point of ``swarm_env.scenarios``.

Load them by name: ``swarm_env.load_scenario("thesis")``; list them with
:func:`swarm_env.scenario.builtin_scenarios`.
"""
