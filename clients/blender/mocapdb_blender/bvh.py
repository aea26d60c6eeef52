"""BVH text in and out, pure Python (no bpy: it runs in the worker thread).

Conventions: offsets and positions in the file's units; rotation channels
in degrees, applied in the order listed (intrinsic: R = R_c1 R_c2 R_c3).
"""

# Bounds on what a file may make us allocate.
MAX_JOINTS = 10000
MAX_VALUES = 200_000_000


class BvhError(ValueError):
    pass


class Joint:
    __slots__ = ("name", "parent", "offset", "channels", "end_site")

    def __init__(self, name, parent):
        self.name = name
        self.parent = parent  # index, -1 for a root
        self.offset = (0.0, 0.0, 0.0)
        self.channels = []
        self.end_site = None


class Bvh:
    def __init__(self):
        self.joints = []
        self.frame_time = 0.0
        self.frames = []  # per frame, a list of floats (all channels)

    @property
    def fps(self):
        return 1.0 / self.frame_time if self.frame_time > 0 else 0.0

    def channel_starts(self):
        starts, n = [], 0
        for j in self.joints:
            starts.append(n)
            n += len(j.channels)
        return starts, n

    def index(self):
        return {j.name: i for i, j in enumerate(self.joints)}


def parse(text, name="BVH"):
    """Parses a whole BVH (a MOTION section may be missing: zero frames)."""
    tokens = []  # (token, line)
    for ln, line in enumerate(text.splitlines(), 1):
        for t in line.split():
            tokens.append((t, ln))
    pos = 0

    def next_tok(what):
        nonlocal pos
        if pos >= len(tokens):
            raise BvhError("%s: unexpected end of file, expected %s"
                           % (name, what))
        t = tokens[pos]
        pos += 1
        return t

    def number(what):
        t, ln = next_tok(what)
        try:
            return float(t)
        except ValueError:
            raise BvhError("%s:%d: expected %s, got %r"
                           % (name, ln, what, t)) from None

    def expect(word):
        t, ln = next_tok(word)
        if t.upper() != word.upper():
            raise BvhError("%s:%d: expected %s, got %r" % (name, ln, word, t))

    b = Bvh()
    expect("HIERARCHY")
    stack = []
    t, ln = next_tok("ROOT")
    if t.upper() != "ROOT":
        raise BvhError("%s:%d: expected ROOT, got %r" % (name, ln, t))
    while True:
        if t.upper() in ("ROOT", "JOINT"):
            jname, _ = next_tok("a joint name")
            if len(b.joints) >= MAX_JOINTS:
                raise BvhError("%s:%d: more than %d joints"
                               % (name, ln, MAX_JOINTS))
            j = Joint(jname, stack[-1] if stack else -1)
            b.joints.append(j)
            stack.append(len(b.joints) - 1)
            expect("{")
            expect("OFFSET")
            j.offset = (number("x"), number("y"), number("z"))
            t, ln = next_tok("CHANNELS")
            if t.upper() == "CHANNELS":
                n = int(number("a channel count"))
                if not 0 <= n <= 9:
                    raise BvhError("%s:%d: %d channels" % (name, ln, n))
                j.channels = [next_tok("a channel")[0] for _ in range(n)]
                t, ln = next_tok("JOINT, End Site or }")
            continue
        if t.upper() == "END":
            expect("Site")
            expect("{")
            expect("OFFSET")
            b.joints[stack[-1]].end_site = (number("x"), number("y"),
                                            number("z"))
            expect("}")
        elif t == "}":
            stack.pop()
            if not stack:
                break
        else:
            raise BvhError("%s:%d: unexpected %r" % (name, ln, t))
        t, ln = next_tok("JOINT, End Site or }")
    if pos >= len(tokens):
        return b
    t, ln = next_tok("MOTION")
    if t.upper() == "ROOT":
        raise BvhError("%s:%d: a second ROOT is not supported" % (name, ln))
    if t.upper() != "MOTION":
        raise BvhError("%s:%d: expected MOTION, got %r" % (name, ln, t))
    expect("Frames:")
    count = int(number("a frame count"))
    expect("Frame")
    expect("Time:")
    b.frame_time = number("a frame time")
    _, width = b.channel_starts()
    if count < 0 or count * width > MAX_VALUES:
        raise BvhError("%s: %d frames of %d channels is out of bounds"
                       % (name, count, width))
    values = tokens[pos:pos + count * width]
    if len(values) < count * width:
        raise BvhError("%s: %d frames announced, %d values for %d"
                       % (name, count, len(values), count * width))
    try:
        flat = [float(v) for v, _ in values]
    except ValueError as e:
        raise BvhError("%s: a frame value is not a number (%s)" % (name, e))
    b.frames = [flat[i * width:(i + 1) * width] for i in range(count)]
    return b


def write(b):
    """BVH text of b (joints in order, parents before children)."""
    out = ["HIERARCHY"]
    children = [[] for _ in b.joints]
    for i, j in enumerate(b.joints):
        if j.parent >= 0:
            children[j.parent].append(i)

    def emit(i, depth):
        j = b.joints[i]
        ind = "\t" * depth
        out.append("%s%s %s" % (ind, "JOINT" if depth else "ROOT", j.name))
        out.append(ind + "{")
        out.append("%s\tOFFSET %.6f %.6f %.6f" % (ind, *j.offset))
        out.append("%s\tCHANNELS %d %s" % (ind, len(j.channels),
                                           " ".join(j.channels)))
        for c in children[i]:
            emit(c, depth + 1)
        if j.end_site is not None:
            out.append(ind + "\tEnd Site")
            out.append(ind + "\t{")
            out.append("%s\t\tOFFSET %.6f %.6f %.6f" % (ind, *j.end_site))
            out.append(ind + "\t}")
        out.append(ind + "}")

    roots = [i for i, j in enumerate(b.joints) if j.parent < 0]
    if len(roots) != 1:
        raise BvhError("a BVH has one root; got %d" % len(roots))
    emit(roots[0], 0)
    out.append("MOTION")
    out.append("Frames: %d" % len(b.frames))
    out.append("Frame Time: %.8f" % b.frame_time)
    for f in b.frames:
        out.append(" ".join("%.6f" % v for v in f))
    return "\n".join(out) + "\n"
