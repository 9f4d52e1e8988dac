"""The lockstep sample gate: when a loop may compute a sample (pure Python)."""
from peltier_chamber.nodes.sync import SampleGate


def make_gate():
    g = SampleGate()
    g.add_input('air', required=False)       # the trigger
    g.add_input('reference')
    g.add_input('inner', lag_s=1.0, required=False)
    return g


def test_waits_for_every_required_input_of_the_same_sample():
    g = make_gate()
    g.update('air', 5.0, 20.1)
    assert not g.offer(5.0, now_wall_s=0.0)
    assert g.missing(5.0) == ['reference']
    g.update('reference', 4.0, 4.0)          # the previous sample's reference is not enough
    assert g.missing(5.0) == ['reference']
    g.update('reference', 5.0, 4.5)
    assert g.offer(5.0, now_wall_s=0.1)
    assert g.value('reference') == 4.5


def test_lagged_input_accepts_the_previous_sample():
    g = make_gate()
    g.set_required('inner', True)
    g.update('reference', 5.0, 4.0)
    g.update('inner', 3.0, False)
    assert g.missing(5.0) == ['inner']
    g.update('inner', 4.0, True)
    assert g.missing(5.0) == []


def test_timeout_counts_from_the_first_offer_of_a_sample():
    g = make_gate()
    assert not g.offer(7.0, now_wall_s=10.0)
    assert not g.timed_out(10.5, timeout_s=1.0)
    assert not g.offer(7.0, now_wall_s=10.8)  # the same sample again: the clock keeps running
    assert g.timed_out(11.0, timeout_s=1.0)
    g.done()
    assert g.pending is None and not g.timed_out(99.0, timeout_s=1.0)


def test_a_late_input_is_awaited_while_its_node_is_there():
    g = make_gate()
    g.update('air', 7.0, 20.0)
    assert not g.offer(7.0, now_wall_s=10.0)                   # reference late
    there = {'reference': True}.__getitem__
    gone = {'reference': False}.__getitem__
    assert not g.must_compute(10.99, 1.0, 30.0, gone)          # under sync_timeout_s
    assert g.must_compute(11.0, 1.0, 30.0, gone)               # its node is gone
    assert not g.must_compute(39.99, 1.0, 30.0, there)         # there: wait on
    assert g.must_compute(40.0, 1.0, 30.0, there)              # stall_timeout_s
    g.update('reference', 7.0, 4.0)
    assert g.offer(7.0, now_wall_s=12.0)
    g.done()
    assert not g.must_compute(99.0, 1.0, 30.0, gone)           # nothing pending


def test_an_excused_input_is_not_waited_for_that_sample_only():
    # plant_sim dropped the air reading of sample 5: the air loop computes no face reference
    # for it. The face loop's gate is excused for 5 (no wall time waited), keeps the last
    # value (stamp 4, so its age still counts), and waits again at sample 6
    g = make_gate()
    g.update('air', 4.0, 20.0)
    g.update('reference', 4.0, 4.25)
    g.update('air', 5.0, 20.1)
    assert not g.offer(5.0, now_wall_s=0.0) and g.missing(5.0) == ['reference']
    g.excuse('reference', 5.0)
    assert g.offer(5.0, now_wall_s=0.0) and g.missing(5.0) == []
    assert (g.value('reference'), g.stamp('reference')) == (4.25, 4.0)
    g.done()
    g.update('air', 6.0, 20.2)
    assert not g.offer(6.0, now_wall_s=0.0) and g.missing(6.0) == ['reference']
    # a lagged input excused for sample 5 satisfies sample 6 (the state of 5 never comes)
    g.set_required('inner', True)
    g.update('reference', 6.0, 4.5)
    g.update('inner', 4.0, False)
    assert g.missing(6.0) == ['inner']
    g.excuse('inner', 5.0)
    assert g.missing(6.0) == [] and g.missing(7.0) == ['reference', 'inner']
    g.excuse('inner', 3.0)                   # an older excuse does not move it back
    assert g.missing(6.0) == []


def test_a_sample_whose_input_a_later_sample_overtook_is_superseded():
    # the graph went on without the face reading of sample 5 (dropped): a face reading of 6
    # must not stand in for it, so sample 5 is superseded (the loop skips it), 6 is not
    g = make_gate()
    g.update('reference', 5.0, 4.0)
    assert not g.superseded(5.0)
    g.update('reference', 6.0, 4.1)
    assert g.superseded(5.0) and not g.superseded(6.0)
    g.set_required('inner', True)
    g.update('inner', 9.0, False)            # a lagged input ahead does not supersede
    assert not g.superseded(6.0)
