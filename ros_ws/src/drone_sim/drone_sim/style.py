"""The colours of every figure and Rerun view: one colour per method, one per thing in the arena,
one colour map for cost and another for reward, the same in matplotlib and in Rerun.

    rgb(name)        (r, g, b) 0–255 of a method ('micrl', 'icrl', …, 'expert') or an arena
                     part ('goal', 'obstacle', 'walls', 'demonstration')
    mpl(name)        the same as a matplotlib colour (0–1 floats)
    COST_CMAP        'magma': dark = low cost, bright = high cost (to avoid)
    REWARD_CMAP      'viridis': dark = low reward, bright = high reward (to seek)

The method colours are the Okabe–Ito palette (distinguishable with the common colour-vision
deficiencies); red and green are kept for the obstacle (and obstacle contacts) and the goal.
"""

from __future__ import annotations

#: method → RGB (methods not listed: FALLBACK in order of appearance).
METHOD_RGB = {
    'micrl': (86, 180, 233),        # sky blue
    'micrl-paper': (0, 114, 178),   # blue
    'icrl': (230, 159, 0),          # orange
    'icrl-pre': (204, 121, 167),    # reddish purple
    'meta-irl': (0, 158, 115),      # bluish green
    'pooled': (150, 150, 150),      # grey: the pooled control
    'pooled-tuned': (100, 100, 100),  # dark grey: the pooled control at its own tuning
    'expert': (240, 240, 240),      # white on the dark Rerun view; EXPERT_ON_LIGHT on paper
}
EXPERT_ON_LIGHT = (40, 40, 40)
FALLBACK = ((240, 228, 66), (213, 94, 0), (120, 80, 40), (100, 100, 100))
#: colour names of the RGBs above, for text legends.
COLOR_NAMES = {(86, 180, 233): 'sky blue', (0, 114, 178): 'blue', (230, 159, 0): 'orange',
               (204, 121, 167): 'purple', (0, 158, 115): 'green', (150, 150, 150): 'grey',
               (240, 240, 240): 'white', (40, 40, 40): 'black', (240, 228, 66): 'yellow',
               (213, 94, 0): 'vermillion', (120, 80, 40): 'brown', (100, 100, 100): 'dark grey'}
#: the arena and the outcomes of a flight.
SCENE_RGB = {'goal': (40, 200, 70), 'obstacle': (230, 50, 40), 'walls': (150, 150, 150),
             'demonstration': (255, 255, 255)}
CONTACT_RGB = {'obstacle': (230, 50, 40), 'wall': (150, 150, 150)}
COST_CMAP = 'magma'
REWARD_CMAP = 'viridis'


def rgb(name: str, light_background: bool = False) -> tuple[int, int, int]:
    """The colour of a method or arena part (FALLBACK's first for an unknown name)."""
    if name == 'expert' and light_background:
        return EXPERT_ON_LIGHT
    return METHOD_RGB.get(name) or SCENE_RGB.get(name) or FALLBACK[0]


def mpl(name: str) -> tuple[float, float, float]:
    """``rgb(name)`` for matplotlib on a white page."""
    return tuple(v / 255.0 for v in rgb(name, light_background=True))
