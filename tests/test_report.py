"""Cost report: SOPs against an independent count from the reference's spikes, energy and
memory sums, per-core resources against the partition, JSON/CSV/Markdown output."""

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest

from snnmap.compilers.pipeline import compile_graph
from snnmap.errors import SnnmapError
from snnmap.hw_models import load_target
from snnmap.ir import nodes as ir
from snnmap.ir.graph import Edge, Graph
from snnmap.reference import run_reference
from snnmap.reports import cost
from snnmap.reports.cost import FORMAT, VERSION, cost_report, load_report, totals_schema, write_report
from snnmap.reports.counting import projection_fanout, sops_from_spikes
from snnmap.sim import simulate


def small_target():
    """generic-core shrunk so that the small network spreads over several cores, tiles and chips."""
    base = load_target("generic-core")
    chip = dataclasses.replace(base.chip, cores_per_chip=4, cores_per_tile=2, mesh_rows=1, mesh_cols=2, max_chips=64)
    return dataclasses.replace(base, chip=chip, core=dataclasses.replace(base.core, neurons_per_core=16))


def _lif(threshold: float = 0.5) -> ir.LIF:
    f = lambda v: np.asarray(v, np.float32)  # noqa: E731
    return ir.LIF(alpha=f(0.6), gain=f(1.0), v_threshold=f(threshold))


def small_network(rng: np.random.Generator) -> Graph:
    """image -> conv 3x3 (pad 1) -> LIF -> maxpool 2 -> flatten -+-> concat -> fc -> LIF -> out
    kinematics -> fc -> LIF ------------------------------------+"""
    w = lambda *shape: (rng.standard_normal(shape) * 2.0 / np.sqrt(np.prod(shape[1:]))).astype(np.float32)  # noqa: E731
    nodes = {
        "image": ir.Input((1, 8, 8)), "conv": ir.Conv2d(w(3, 1, 3, 3), w(3), (1, 1), (1, 1)), "conv_lif": _lif(),
        "pool": ir.MaxPool2d((2, 2)), "flat": ir.Flatten(),
        "kin": ir.Input((3,)), "fk": ir.Linear(w(4, 3), w(4)), "fk_lif": _lif(),
        "cat": ir.Concat(), "fc": ir.Linear(w(5, 52), w(5)), "fc_lif": _lif(), "out": ir.Output(),
    }
    edges = [Edge("image", "conv"), Edge("conv", "conv_lif"), Edge("conv_lif", "pool"), Edge("pool", "flat"),
             Edge("kin", "fk"), Edge("fk", "fk_lif"), Edge("flat", "cat", 0), Edge("fk_lif", "cat", 1),
             Edge("cat", "fc"), Edge("fc", "fc_lif"), Edge("fc_lif", "out")]
    return Graph(nodes, edges)


def frames(rng: np.random.Generator, steps: int = 8, batch: int = 2) -> dict[str, np.ndarray]:
    return {"image": (rng.random((steps, batch, 1, 8, 8)) < 0.3).astype(np.float32),
            "kin": rng.standard_normal((steps, batch, 3)).astype(np.float32)}


@pytest.fixture(scope="module")
def run():
    rng = np.random.default_rng(0)
    compiled = compile_graph(small_network(rng), small_target(), frames(rng))
    inputs = frames(rng)
    trace, ref = simulate(compiled.program, inputs), run_reference(compiled.qgraph, inputs)
    return compiled, inputs, trace, ref, cost_report(compiled.program, trace)


def test_the_network_spreads_over_chips_and_fires(run):
    compiled, _, trace, _, report = run
    assert report.totals["cores"] > 4 and report.totals["chips"] > 1
    assert all(trace.spikes[p].any() for p in trace.spikes)
    assert report.totals["hops_ew"] > 0 and report.totals["dense_macs"] > 0


def test_sop_total_equals_an_independent_count_from_the_reference_spikes(run):
    compiled, inputs, trace, ref, report = run
    total, nonzero = sops_from_spikes(compiled.qgraph, ref.spikes, inputs)
    assert report.totals["sops"] == trace.counters["sops"].sum() == total > 0
    assert report.totals["sops_nonzero"] == trace.counters["sops_nonzero"].sum() == nonzero
    assert report.layers["sops"].sum() == total and report.layers["sops_nonzero"].sum() == nonzero
    assert report.totals["sops_per_step"] == pytest.approx(total / (8 * 2))


def test_sops_with_and_without_pool_ops_against_an_independent_count(run):
    """The max-pool OR neurons' ops, counted apart (NeuroBench and the CNN twin count no pooling ops)."""
    compiled, inputs, _, ref, report = run
    q, t = compiled.qgraph, report.totals
    pools = {name for name, pop in q.populations.items() if pop.kind == "pool"}
    assert pools == {"pool"}
    pool_ops, _ = sops_from_spikes(dataclasses.replace(q, projections=tuple(p for p in q.projections if p.dst in pools)), ref.spikes, inputs)
    weight_ops, _ = sops_from_spikes(dataclasses.replace(q, projections=tuple(p for p in q.projections if p.dst not in pools)), ref.spikes, inputs)
    assert t["sops_pool"] == pool_ops > 0 and t["sops_weights"] == weight_ops > 0 and t["sops"] == pool_ops + weight_ops
    assert t["sops_pool_share"] == pytest.approx(pool_ops / t["sops"])
    assert t["sops_weights_per_step"] == pytest.approx(weight_ops / 16) and t["sops_pool_per_step"] == pytest.approx(pool_ops / 16)
    assert t["sops_over_macs"] == pytest.approx(t["sops"] / t["macs"])
    assert t["sops_weights_over_macs"] == pytest.approx(weight_ops / t["macs"]) and t["sops_weights_over_macs"] < t["sops_over_macs"]
    layers = report.layers.set_index("layer")
    assert layers.loc["pool", "sops_weights"] == 0 and layers.loc["pool", "sops"] == pool_ops
    assert layers["sops_weights"].sum() == weight_ops
    assert (layers.drop("pool")["sops_weights"] == layers.drop("pool")["sops"]).all()
    table = report.conventions()
    assert list(table["sops"]) == [t["sops"], weight_ops] and "NeuroBench" in table["convention"].iloc[1]
    assert "## SOPs against the CNN twin's MACs" in report.to_markdown() and "| weight layers only (NeuroBench, sinabs)" in report.to_markdown()


def test_analytic_fanout_matches_the_compiled_synapse_rows(run):
    compiled, *_ = run
    q, index = compiled.qgraph, compiled.index
    rows = np.zeros(index.sources, np.int64)
    for p in q.projections:
        if p.src in q.inputs and q.inputs[p.src].encoding == "dense":
            continue
        fan = projection_fanout(p, q.source_shape(p.src), q.populations[p.dst].shape).ravel()
        rows[index.offsets[p.src]:index.offsets[p.src] + fan.size] += fan
    np.testing.assert_array_equal(rows, np.diff(compiled.synapses.indptr))


def test_a_corner_spike_of_a_padded_3x3_conv_costs_4_sops_per_output_channel():
    rng = np.random.default_rng(1)
    weight = (rng.uniform(0.5, 1.0, (2, 1, 3, 3)) * rng.choice([-1, 1], (2, 1, 3, 3))).astype(np.float32)
    graph = Graph({"image": ir.Input((1, 5, 5)), "conv": ir.Conv2d(weight, None, (1, 1), (1, 1)), "lif": _lif(100.0), "out": ir.Output()},
                  [Edge("image", "conv"), Edge("conv", "lif"), Edge("lif", "out")])
    compiled = compile_graph(graph, load_target("generic-core"), {"image": (rng.random((4, 1, 1, 5, 5)) < 0.5).astype(np.float32)})
    image = np.zeros((1, 1, 1, 5, 5), np.float32)
    image[0, 0, 0, 0, 0] = 1
    trace = simulate(compiled.program, {"image": image})
    ref = run_reference(compiled.qgraph, {"image": image})
    assert sops_from_spikes(compiled.qgraph, ref.spikes, {"image": image}) == (8, 8)
    assert trace.counters["sops"].sum() == 8 and cost_report(compiled.program, trace).totals["sops"] == 8
    fan = projection_fanout(compiled.qgraph.projections[0], (1, 5, 5), (2, 5, 5))[0]
    assert fan[0, 0] == fan[4, 4] == 8 and fan[0, 2] == 12 and fan[2, 2] == 18


def test_energy_split_sums_to_the_total_and_static_power_is_charged(run):
    compiled, _, trace, _, report = run
    t = report.totals
    terms = [k for k in t if k.startswith("energy_") and k not in ("energy_pj", "energy_per_step_pj")]
    assert len(terms) == 8
    assert sum(t[k] for k in terms) == pytest.approx(t["energy_pj"])
    assert report.layers["energy_pj"].sum() + t["energy_static_pj"] == pytest.approx(t["energy_pj"])
    assert report.cores["energy_pj"].sum() + t["energy_static_pj"] == pytest.approx(t["energy_pj"])
    e = compiled.program.target.energy
    assert t["energy_sops_pj"] == pytest.approx(t["sops"] * e.synaptic_op_pj)
    assert t["energy_hops_ns_pj"] == pytest.approx(t["hops_ns"] * e.hop_north_south_pj)
    assert t["energy_per_step_pj"] == pytest.approx(t["energy_pj"] / t["frames"])
    target = compiled.program.target
    hot = dataclasses.replace(target, energy=dataclasses.replace(target.energy, static_power_mw=2.0))
    static = cost_report(compiled.program, trace, target=hot).totals
    run_ns = trace.latency_cycles.sum() * 1000 / target.timing.clock_mhz
    assert run_ns > 0 and static["energy_static_pj"] == pytest.approx(2.0 * run_ns)
    assert static["energy_pj"] == pytest.approx(t["energy_pj"] + static["energy_static_pj"])


def test_cnn_comparison_reports_both_estimates_and_the_target_one(run):
    compiled, _, _, _, report = run
    t, e = report.totals, compiled.program.target.energy
    assert t["macs"] == t["macs_per_step"] * t["frames"] == sum(compiled.program.metadata["cnn_macs_per_step"].values()) * 16
    assert t["cnn_compute_pj"] == pytest.approx(t["macs"] * e.mac_pj)
    assert t["snn_compute_pj"] == pytest.approx(t["sops"] * e.ac_pj + t["dense_macs"] * e.mac_pj)
    assert t["weight_read_snn_pj"] == 20.0 * 8 / 64 and t["weight_read_cnn_pj"] == 10.0
    assert t["snn_memory_pj"] == pytest.approx(t["snn_compute_pj"] + (t["sops"] + t["dense_macs"]) * 2.5)
    estimates = list(report.comparison["estimate"])
    assert estimates[0].startswith("compute-only") and estimates[1].startswith("memory-inclusive") and "generic-core" in estimates[2]
    assert report.comparison["snn_pj"].iloc[2] == t["energy_pj"]
    assert "Horowitz" in report.sources["horowitz.sram_read_64bit_32kb"]
    assert all(f"energy.{name}" in report.sources for name in ("synaptic_op_pj", "mac_pj", "ac_pj", "static_power_mw"))


def test_memory_bits_and_core_resources(run):
    compiled, _, trace, _, report = run
    t, target = report.totals, compiled.program.target
    assert t["memory_bits"] == t["memory_weight_bits"] + t["memory_state_bits"] + t["memory_routing_bits"]
    for key in ("memory_weight_bits", "memory_state_bits", "memory_routing_bits", "memory_bits", "neurons", "synapses"):
        assert report.layers[key].sum() == t[key], key
    n = target.neuron
    assert t["memory_state_bits"] == t["neurons"] * (n.state_bits + n.threshold_bits + n.bias_bits)
    assert t["memory_weight_bits"] == t["synapses"] * (n.weight_bits + target.core.synapse_index_bits)
    assert t["memory_routing_bits"] == compiled.partition.core_routes.sum() * target.core.routing_entry_bits
    cores, part = report.cores, compiled.partition
    np.testing.assert_array_equal(cores["neurons"], part.core_neurons)
    np.testing.assert_array_equal(cores["synapses"], part.core_synapses)
    np.testing.assert_array_equal(cores["input_axons"], part.core_axons)
    np.testing.assert_array_equal(cores["routes"], part.core_routes)
    np.testing.assert_allclose(cores["busy_cycles"], trace.counters["cycles"].sum(axis=(0, 1)))
    assert cores["synapse_bits"].sum() == t["memory_weight_bits"]
    assert (cores["neuron_util"] <= 1).all() and t["cores"] == len(cores)


def test_latency_totals(run):
    _, _, trace, _, report = run
    t = report.totals
    assert t["latency_cycles"] == pytest.approx(trace.latency_cycles.mean())
    assert t["latency_max_cycles"] == trace.latency_cycles.max()
    assert t["latency_us"] == pytest.approx(t["latency_cycles"] / 1000.0)


def _wave_work(program, spikes: dict, inputs: dict) -> np.ndarray:
    """Busy cycles [waves, frames, cores] counted from the reference's spikes and the synapse table
    (not the trace, nor the route table): SOPs on the core of each synapse's target, one packet per
    spiking source and distinct target core on the sender (the host's on the receiver), every
    neuron's update, the dense inputs' MACs."""
    timing, cores = program.target.timing, program.cores
    source = np.repeat(np.arange(program.sources), np.diff(program.synapse_indptr))
    target_core = program.core_of[program.synapse_target]
    senders = [(pop.offset, pop.size, spikes[pop.name]) for pop in program.populations]
    senders.insert(0, (program.input_offsets["image"], 64, inputs["image"]))
    frames = inputs["image"].shape[0] * inputs["image"].shape[1]
    work = np.zeros((len(senders), frames, cores))
    for wave, (offset, size, fired) in enumerate(senders):
        fired = fired.reshape(frames, size).astype(np.float64)
        mine = (source >= offset) & (source < offset + size)
        synapses_to = np.zeros((size, cores))
        np.add.at(synapses_to, (source[mine] - offset, target_core[mine]), 1)
        reached = (synapses_to > 0).astype(np.float64)
        if wave == 0:  # the host's packets are charged on the receiving core
            packets = np.sign(fired) @ reached
        else:
            packets = np.zeros((frames, cores))
            np.add.at(packets.T, program.core_of[offset:offset + size], (np.sign(fired) * reached.sum(axis=1)).T)
            work[wave] += np.bincount(program.core_of[offset:offset + size], minlength=cores) * timing.neuron_update_ns
        work[wave] += fired @ synapses_to * timing.synaptic_op_ns + packets * timing.spike_packet_ns
    for d in program.dense:
        rows = program.population(d.population).offset + np.arange(d.weight.shape[0])
        work[0] += np.bincount(program.core_of[rows], minlength=cores) * d.weight.shape[1] * timing.synaptic_op_ns
    return timing.cycles(1.0) * work


def test_the_critical_core_of_every_wave_matches_an_independent_count(run):
    compiled, inputs, trace, ref, report = run
    program = compiled.program
    work = _wave_work(program, ref.spikes, inputs)
    np.testing.assert_allclose(work.sum(axis=0), trace.counters["cycles"].reshape(work.shape[1:]))  # the simulator's own total
    np.testing.assert_allclose(cost.wave_busy_cycles(program, trace), work, atol=1e-6)
    waves = report.waves
    leader = work.argmax(axis=2)
    assert list(waves["population"]) == [cost.INPUT_ROW] + [p.name for p in program.populations]
    assert list(waves["critical_core"]) == [int(np.bincount(row).argmax()) for row in leader]
    np.testing.assert_allclose(waves["busy_cycles"], work.max(axis=2).sum(axis=1))
    step = trace.latency_cycles.sum()
    np.testing.assert_allclose(waves["step_share"], work.max(axis=2).sum(axis=1) / step)
    assert waves["busy_cycles"].sum() < step  # sequential waves: the busiest cores, the routes and the barrier make the step
    np.testing.assert_array_equal(waves["cores_busy"], (work.sum(axis=1) > 0).sum(axis=1))
    t = report.totals
    worst = int(np.argmax(waves["step_share"]))
    assert t["step_timing"] == "sequential waves" and (t["critical_core"], t["critical_core_share"]) == (
        waves["critical_core"][worst], waves["step_share"][worst])
    assert "## Waves" in report.to_markdown() and f"critical core {t['critical_core']}" in report.to_markdown()


def test_a_pipelined_step_has_one_critical_core_the_busiest_over_all_waves(run):
    compiled, inputs, trace, ref, report = run
    delayed = dataclasses.replace(compiled.program.target, neuron=dataclasses.replace(compiled.program.target.neuron, synaptic_delay=1))
    program = dataclasses.replace(compiled.program, target=delayed)
    trace = simulate(program, inputs)
    work = cost.wave_busy_cycles(program, trace).sum(axis=0)
    t = cost_report(program, trace).totals
    assert t["step_timing"] == "pipelined waves"
    assert t["critical_core"] == int(np.bincount(trace.counters["cycles"].reshape(work.shape).argmax(axis=1)).argmax())
    assert t["critical_core_share"] == pytest.approx(trace.counters["cycles"].max(axis=2).sum() / trace.latency_cycles.sum())


def test_every_totals_key_is_documented_and_the_json_round_trips(run, tmp_path):
    *_, report = run
    schema = totals_schema()  # keys documented as present only when the target prices them may be absent
    assert list(report.totals) == [k for k, (_, meaning) in schema.items() if k in report.totals or "present only" not in meaning]
    for key in ("neurons", "synapses", "cores", "chips", "sops", "sops_nonzero", "sops_per_step", "macs", "macs_per_step",
                "memory_bits", "energy_pj", "energy_per_step_pj", "latency_cycles", "latency_max_cycles", "latency_us",
                "frames", "steps", "batch", "alpha", "gain", "target"):
        assert f"``{key}``" in cost.__doc__, key
    document = report.to_json()
    assert {"schema", "version", "model", "target", "totals", "layers", "cores", "comparison", "sources"} <= set(document)
    assert (document["schema"], document["version"]) == (FORMAT, VERSION) == ("snnmap-report", 2)
    assert set(document["layers"][0]) == set(cost.LAYER_COLUMNS) and set(document["cores"][0]) == set(cost.CORE_COLUMNS)
    assert [set(row) for row in document["waves"]] == [set(cost.WAVE_COLUMNS)] * len(report.layers)  # populations + the inputs
    assert document["totals"]["alpha"] == pytest.approx(0.6)
    outdir = write_report(report, tmp_path / "report")
    assert load_report(outdir) == json.loads(json.dumps(document)) == document
    assert load_report(outdir / "report.json") == document
    for name in ("report.json", "report.md", "layers.csv", "cores.csv", "totals.csv", "comparison.csv", "waves.csv"):
        assert (outdir / name).is_file(), name
    assert len(pd.read_csv(outdir / "layers.csv")) == len(report.layers)
    assert len(pd.read_csv(outdir / "cores.csv")) == len(report.cores)
    assert list(pd.read_csv(outdir / "waves.csv")["critical_core"]) == list(report.waves["critical_core"])
    totals = pd.read_csv(outdir / "totals.csv")
    assert list(totals.columns) == ["key", "value", "unit", "meaning"] and list(totals["key"]) == list(report.totals)


def test_markdown_renders_all_sections_and_shortens_the_cores_table(run):
    *_, report = run
    text = report.to_markdown(max_cores=2)
    for heading in ("# snnmap cost report", "## Totals", "## Energy against the CNN twin", "## Layers", "## Cores", "## Sources"):
        assert heading in text
    assert "generic-core" in text and "memory-inclusive" in text and "| conv_lif" in text
    assert f"2 of {len(report.cores)} cores shown" in text
    assert "cores shown" not in report.to_markdown(max_cores=1000)


@pytest.mark.parametrize("content", [None, "{not json", json.dumps({"schema": "snnmap-program", "version": 1}),
                                     json.dumps({"schema": "snnmap-report", "version": 99}), "[]"])
def test_a_bad_report_folder_raises_a_one_line_error(tmp_path, content):
    if content is not None:
        (tmp_path / "report.json").write_text(content)
    with pytest.raises(SnnmapError) as info:
        load_report(tmp_path if content is not None else tmp_path / "missing")
    assert "\n" not in str(info.value) and ";" in str(info.value)


def test_an_edited_report_is_refused_and_a_version_1_report_loads_unchecked(run, tmp_path):
    *_, report = run
    outdir = write_report(report, tmp_path / "report")
    stored = json.loads((outdir / "report.json").read_text())
    assert "json_sha256" in stored and load_report(outdir) == report.to_json()
    edited = {**stored, "totals": {**stored["totals"], "energy_pj": stored["totals"]["energy_pj"] * 1.05}}
    (outdir / "report.json").write_text(json.dumps(edited))
    with pytest.raises(SnnmapError, match="does not match its checksum"):
        load_report(outdir)
    (outdir / "report.json").write_text(json.dumps({k: v for k, v in edited.items() if k != "json_sha256"}))
    with pytest.raises(SnnmapError, match="has no checksum"):
        load_report(outdir)
    old = {k: v for k, v in edited.items() if k != "json_sha256"} | {"version": 1}
    (outdir / "report.json").write_text(json.dumps(old))
    assert load_report(outdir)["totals"]["energy_pj"] == edited["totals"]["energy_pj"]


def test_write_report_refuses_a_file_as_folder(run, tmp_path):
    *_, report = run
    (tmp_path / "f").write_text("x")
    with pytest.raises(SnnmapError, match="is a file"):
        write_report(report, tmp_path / "f")
