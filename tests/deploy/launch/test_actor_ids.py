"""The coordinator's actor ids: free ones handed out lowest first, held while an actor is up, freed when it
leaves or when one handed out never came up, and a refusal that says why."""

from lanebus.deploy.launch.coordinator import ActorIds


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_ids_after_the_local_actors_are_handed_out_once_each():
    ids = ActorIds(first=2, limit=5, clock=Clock())
    assert [ids.take() for _ in range(4)] == [2, 3, 4, None]
    assert ids.handed_out == 3


def test_an_id_is_held_while_its_actor_is_up_and_freed_when_it_leaves():
    clock = Clock()
    ids = ActorIds(first=0, limit=2, lease_s=60, clock=clock)
    assert ids.take() == 0
    ids.on_alive(0, True)
    clock.t = 1000.0  # long past the lease: the token holds it
    assert ids.take() == 1 and ids.take() is None
    ids.on_alive(0, False)  # actor 0 ended
    assert ids.take() == 0


def test_an_id_whose_actor_never_came_up_is_handed_out_again_after_the_lease():
    clock = Clock()
    ids = ActorIds(first=0, limit=1, lease_s=60, clock=clock)
    assert ids.take() == 0
    clock.t = 59.0
    assert ids.take() is None
    clock.t = 61.0
    assert ids.take() == 0


def test_an_actor_started_with_its_own_id_is_not_given_that_id_again():
    ids = ActorIds(first=0, limit=3, clock=Clock())
    ids.on_alive(0, True)  # `lanebus actor --id 0` elsewhere
    assert ids.take() == 1


def test_the_refusal_says_why():
    assert "ids 1..2 are all taken" in ActorIds(first=1, limit=3).refusal("r")
    assert "--actor-ids above 2" in ActorIds(first=2, limit=2).refusal("r")
