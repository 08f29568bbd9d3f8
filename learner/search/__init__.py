"""Gradient-free policy search: hill-climbing and evolution strategies.

    role            SearchLearner: generations out as seeds, scores in, theta updated
    rules           the update rules (ES, hill-climbing)
    fitness_inbox   Fitness messages checked against the open generation
"""
