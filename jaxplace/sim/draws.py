"""numpy's default generator (``np.random.default_rng``: PCG64) read from its raw
64-bit outputs, so that a host loop can find where each draw of a long, data-dependent
sequence of draws falls in the generator's stream without calling the generator,
and the draws' values can then be computed for all of them at once (``sampling``).

What each ``Generator`` method consumes (numpy 1.26 to 2.4, ``distributions.c`` and
``pcg64.h``), word ``p`` being the generator's ``p``-th raw output:

- ``random()``: one word, ``(w >> 11) * 2**-53`` (``double``);
- ``integers(n)`` (``n`` up to ``2**32``): nothing for ``n = 1``; else a 32-bit draw
  ``u`` by Lemire's method, ``(u * n) >> 32``, drawn again while the low 32 bits of
  ``u * n`` are below ``(2**32 - n) % n`` (``rejection_threshold``). A 32-bit draw
  takes the high half of the word the previous 32-bit draw split, if that one is still
  buffered, else splits a new word (its low half now, its high half buffered). Draws of
  64 bits leave the buffer alone;
- ``normal`` and ``lognormal``: per value, one word on the ziggurat's fast path
  (99 % of words), value ``rabs * WI[idx]`` with its sign, then
  ``loc + scale * x`` (and ``exp``); more words, data-dependent, otherwise. Those are
  never emulated: a caller positions a real generator there (``generator_at``) and
  reads back where it ended (``position_after``).

``Words`` holds the outputs from a generator's state on (drawn from a copy: the
generator itself does not move) and grows on demand; positions are global word
indices, 32-bit halves are numbered ``2 p`` (low) and ``2 p + 1`` (high).
"""

from __future__ import annotations

import sys

import numpy as np

MASK32 = 0xFFFFFFFF
#: PCG64's LCG multiplier (128 bits); the state after ``p`` words is ``S_p``.
MULTIPLIER = 0x2360ED051FC65DA44385DF649FCCF645
MASK128 = (1 << 128) - 1


def rejection_threshold(n: int) -> int:
    """Lemire's rejection bound of ``integers(n)``: a 32-bit draw ``u`` is drawn again
    while ``(u * n) & MASK32`` is below it (0: never; ``n`` a power of two, or 1)."""
    return 0 if n <= 1 else (2**32 - n) % n


class Words:
    """The raw outputs of a PCG64 generator from its current state on (module doc),
    grown on demand (``grow``), with the draws they make, for all words at once:

    - ``raw`` uint64 [M]: the outputs;
    - ``double`` float64 [M]: ``random()`` of each word;
    - ``half`` uint32 [2 M]: the 32-bit halves (low, high, low, ...);
    - ``slow_before`` int32 [M + 1]: how many of the words before each position are
      off the ziggurat's fast path (as the first word of a normal);
      ``normal(positions)``: the standard normal of words on it.

    Arrays are views of buffers that ``grow`` may replace: take them again after it.
    The generator itself is not moved (the words come from a copy of its state)."""

    def __init__(self, generator: np.random.Generator, size_hint: int = 1 << 16):
        state = generator.bit_generator.state
        if state.get("bit_generator") != "PCG64":
            raise TypeError(f"draws.Words: needs a PCG64 generator, not {state.get('bit_generator')}")
        if state["has_uint32"]:
            raise ValueError("draws.Words: the generator holds a buffered 32-bit half")
        self.start = int(state["state"]["state"])
        self.inc = int(state["state"]["inc"])
        self._source = np.random.PCG64()
        self._source.state = state
        self._scratch = np.random.Generator(np.random.PCG64(0))
        self._at = (0, self.start)
        self._jumps = []  # (a, c): 2**k steps of the LCG are s -> a s + c
        a, c = MULTIPLIER, self.inc
        for _ in range(64):
            self._jumps.append((a, c))
            a, c = (a * a) & MASK128, (a * c + c) & MASK128
        self.size = 0  # words held
        self._raw = np.zeros(0, np.uint64)
        self._double = np.zeros(0, np.float64)
        self._slow = np.zeros(1, np.int32)
        self._hint = max(int(size_hint), 1)

    @property
    def raw(self) -> np.ndarray:
        return self._raw[: self.size]

    @property
    def double(self) -> np.ndarray:
        return self._double[: self.size]

    @property
    def half(self) -> np.ndarray:
        if sys.byteorder == "little":
            return self._raw[: self.size].view(np.uint32)
        out = np.empty(2 * self.size, np.uint32)
        out[0::2], out[1::2] = self.raw & np.uint64(MASK32), self.raw >> np.uint64(32)
        return out

    @property
    def slow_before(self) -> np.ndarray:
        return self._slow[: self.size + 1]

    def normal(self, positions: np.ndarray) -> np.ndarray:
        """The standard normal of the words at ``positions`` (on the fast path), float64."""
        return standard_normal(self._raw[positions])[1]

    def grow(self, size: int) -> None:
        """Hold at least ``size`` words (the buffers at least doubling when full, so
        that growing costs linear time)."""
        if size <= self.size:
            return
        capacity = len(self._raw)
        if size > capacity:
            capacity = max(size, 2 * capacity, self._hint)
            for name in ("_raw", "_double", "_slow"):
                old = getattr(self, name)
                new = np.empty(capacity + (name == "_slow"), old.dtype)
                new[: len(old)] = old
                setattr(self, name, new)
        n = self.size
        size = max(size, min(capacity, n + self._hint))
        w = self._source.random_raw(size - n)
        self._raw[n:size] = w
        self._double[n:size] = (w >> np.uint64(11)).astype(np.float64) * 2.0**-53
        self._slow[n + 1 : size + 1] = np.cumsum(~standard_normal(w)[0], dtype=np.int32) + self._slow[n]
        self.size = size

    def state_at(self, p: int) -> int:
        """The 128-bit LCG state after ``p`` words: jumped ahead by powers of two
        (from the last position asked for, if not behind it)."""
        if p < self._at[0]:
            self._at = (0, self.start)
        q, s = self._at
        delta, k = p - q, 0
        while delta:
            if delta & 1:
                a, c = self._jumps[k]
                s = (a * s + c) & MASK128
            delta, k = delta >> 1, k + 1
        self._at = (p, s)
        return s

    def generator_at(self, p: int, buffered: int = -1) -> tuple[np.random.Generator, int]:
        """A generator that draws exactly what the original one draws after ``p``
        words while holding the 32-bit half ``buffered`` (-1: none), and its LCG
        state (for ``position_after``). One generator, reused: valid until the next
        call."""
        s = self.state_at(p)
        self._scratch.bit_generator.state = self._state(s, buffered)
        return self._scratch, s

    def position_after(
        self, generator: np.random.Generator, p: int, s: int, least: int = 0, limit: int = 1 << 20
    ) -> tuple[int, int]:
        """Where a generator from ``generator_at(p)`` (LCG state ``s``) stands now,
        having drawn at least ``least`` words: (its word position, the 32-bit half it
        holds or -1). Steps the LCG from there until it meets the generator's state:
        linear in the words it drew beyond ``least``."""
        state = generator.bit_generator.state
        q = p + least
        target, s = int(state["state"]["state"]), self.state_at(q) if least else s
        while s != target:
            s, q = (s * MULTIPLIER + self.inc) & MASK128, q + 1
            if q - p > limit:
                raise RuntimeError("draws.position_after: the generator did not come from these words")
        return q, (int(state["uinteger"]) if state["has_uint32"] else -1)

    def _state(self, s: int, buffered: int) -> dict:
        return {
            "bit_generator": "PCG64",
            "state": {"state": s, "inc": self.inc},
            "has_uint32": int(buffered >= 0),
            "uinteger": max(int(buffered), 0),
        }


def standard_normal(words: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each word as the first word of ``standard_normal()``: whether it is on the
    ziggurat's fast path (bool), and the value there (float64, 0 elsewhere)."""
    idx = (words & np.uint64(0xFF)).astype(np.intp)
    r = words >> np.uint64(8)
    negative = (r & np.uint64(1)).astype(bool)
    rabs = (r >> np.uint64(1)) & np.uint64((1 << 52) - 1)
    fast = rabs < ZIGGURAT_KI[idx]
    x = rabs.astype(np.float64) * ZIGGURAT_WI[idx]
    return fast, np.where(fast, np.where(negative, -x, x), 0.0)


def bounded(u: int, n: int) -> int:
    """``integers(n)`` from the 32-bit draw ``u`` when it is accepted (``rejection_threshold``)."""
    return (u * n) >> 32


# numpy's ziggurat tables for the standard normal (``ziggurat_constants.h``: ``ki_double``
# and ``wi_double``). ``ZIGGURAT_WI`` is 0 where ``ZIGGURAT_KI`` is 0 (index 1: never on
# the fast path). ``tests/sim/test_draws.py`` reads both back from numpy's generator.
# fmt: off
ZIGGURAT_KI = np.array([
    4208095142473578, 0, 3387314423973544, 3838760076542274, 4030768804392682, 4136731738896254,
    4203757248105145, 4249917568205994, 4283617341590296, 4309289223136604, 4329489775174550, 4345795907393188,
    4359232558744730, 4370494503737299, 4380069246215646, 4388308869042394, 4395473957549321, 4401761481783924,
    4407323076021240, 4412277362218204, 4416718463613199, 4420722014516422, 4424349484777079, 4427651345409294,
    4430669422005229, 4433438668975191, 4435988524278344, 4438343955930065, 4440526279077425, 4442553800234660,
    4444442329865861, 4446205593658138, 4447855565093316, 4449402736340121, 4450856340408624, 4452224534496486,
    4453514552210512, 4454732830656798, 4455885117109368, 4456976558985043, 4458011780094444, 4458994945550386,
    4459929817254120, 4460819801517196, 4461667990089170, 4462477195632268, 4463249982500384, 4463988693531856,
    4464695473445501, 4465372289331869, 4466020948651920, 4466643115089764, 4467240322552142, 4467813987562542,
    4468365420260672, 4468895834186994, 4469406355006040, 4469898028300364, 4470371826548633, 4470828655385770,
    4471269359229841, 4471694726349190, 4472105493433674, 4472502349725738, 4472885940759935, 4473256871753524,
    4473615710685532, 4473962991097124, 4474299214642296, 4474624853414418, 4474940352071305, 4475246129778808,
    4475542581990776, 4475830082081194, 4476108982842610, 4476379617863426, 4476642302795321, 4476897336520866,
    4477145002230339, 4477385568415884, 4477619289790266, 4477846408136804, 4478067153096380, 4478281742896886,
    4478490385029917, 4478693276879082, 4478890606303906, 4479082552182886, 4479269284918997, 4479450966910588,
    4479627752990372, 4479799790834988, 4479967221347354, 4480130179013872, 4480288792238368, 4480443183654460,
    4480593470417939, 4480739764480586, 4480882172846772, 4481020797814010, 4481155737198612, 4481287084547452,
    4481414929336784, 4481539357158974, 4481660449897960, 4481778285894165, 4481892940099539, 4482004484223382,
    4482112986869492, 4482218513665204, 4482321127382802, 4482420888053758, 4482517853076245, 4482612077316275,
    4482703613202871, 4482792510817576, 4482878817978627, 4482962580320076, 4483043841366126, 4483122642600925,
    4483199023534056, 4483273021761922, 4483344673025224, 4483414011262724, 4483481068661428, 4483545875703378,
    4483608461209170, 4483668852378323, 4483727074826624, 4483783152620564, 4483837108308932, 4483888962951686,
    4483938736146144, 4483986446050596, 4484032109405372, 4484075741551420, 4484117356446452, 4484156966678662,
    4484194583478081, 4484230216725550, 4484263874959345, 4484295565379450, 4484325293849474, 4484353064896186,
    4484378881706674, 4484402746123075, 4484424658634833, 4484444618368474, 4484462623074794, 4484478669113436,
    4484492751434740, 4484504863558830, 4484514997551788, 4484523143998833, 4484529291974394, 4484533429008906,
    4484535541052219, 4484535612433424, 4484533625816926, 4484529562154580, 4484523400633636, 4484515118620291,
    4484504691598554, 4484492093104164, 4484477294653230, 4484460265665252, 4484440973380154, 4484419382768918,
    4484395456437370, 4484369154522621, 4484340434581640, 4484309251471359, 4484275557219678, 4484239300886654,
    4484200428415112, 4484158882469814, 4484114602264271, 4484067523374160, 4484017577536216, 4483964692431365,
    4483908791450714, 4483849793442887, 4483787612441036, 4483722157367660, 4483653331715198, 4483581033200083,
    4483505153387764, 4483425577285833, 4483342182902157, 4483254840764470, 4483163413397547, 4483067754753536,
    4482967709590562, 4482863112794072, 4482753788634692, 4482639549955636, 4482520197281720, 4482395517841076,
    4482265284489409, 4482129254525304, 4481987168383486, 4481838748191074, 4481683696169781, 4481521692864464,
    4481352395175570, 4481175434169564, 4480990412637506, 4480796902367134, 4480594441088331, 4480382529045225,
    4480160625140311, 4479928142586662, 4479684443993061, 4479428835793398, 4479160561915451, 4478878796564388,
    4478582635972392, 4478271088936406, 4477943065929958, 4477597366530538, 4477232664848704, 4476847492576192,
    4476440219183781, 4476009028690434, 4475551892286424, 4475066535915646, 4474550401693506, 4474000601739904,
    4473413862618200, 4472786458058295, 4472114126959004, 4471391972746494, 4470614338917719, 4469774653883156,
    4468865235838896, 4467877045039530, 4466799366045354, 4465619395558397, 4464321701199635, 4462887501169282,
    4461293691124341, 4459511507635972, 4457504658253067, 4455226650325010, 4452616884242348, 4449594783440798,
    4446050695647666, 4441831266659618, 4436714892174061, 4430368316897338, 4422264825074740, 4411517007702132,
    4396496531309976, 4373832704204284, 4335125104963628, 4251099761679434,
], np.uint64)
ZIGGURAT_WI = np.array([
    8.683627060801306e-16, 0.0, 6.354352417405262e-17, 7.454870481247696e-17, 8.3293668157931e-17,
    9.068060405059482e-17, 9.714860076567762e-17, 1.0294750314241019e-16, 1.0823430288447684e-16,
    1.131147019610903e-16, 1.176635945702292e-16, 1.2193617278714363e-16, 1.2597439914637093e-16,
    1.2981099886264032e-16, 1.3347203736824123e-16, 1.3697864842571203e-16, 1.4034823001242382e-16,
    1.4359529452056943e-16, 1.4673208742364422e-16, 1.4976904668391037e-16, 1.5271515003596198e-16,
    1.5557818169460764e-16, 1.5836494009290885e-16, 1.6108140175274928e-16, 1.6373285203969853e-16,
    1.6632399058420835e-16, 1.6885901708676596e-16, 1.713417017655966e-16, 1.737754436586486e-16,
    1.7616331923000996e-16, 1.7850812316976727e-16, 1.8081240285799152e-16, 1.830784876482675e-16,
    1.853085138861802e-16, 1.8750444639373882e-16, 1.896680970077476e-16, 1.918011406483862e-16,
    1.9390512930625104e-16, 1.9598150426628824e-16, 1.9803160683128174e-16, 2.000566877627333e-16,
    2.0205791562071654e-16, 2.0403638415480212e-16, 2.0599311887403706e-16, 2.079290829041402e-16,
    2.0984518222370352e-16, 2.1174227035760342e-16, 2.1362115259449868e-16, 2.1548258978581458e-16,
    2.1732730177564367e-16, 2.191559705042727e-16, 2.2096924282235318e-16, 2.2276773304789553e-16,
    2.2455202529414355e-16, 2.263226755928568e-16, 2.280802138345017e-16, 2.2982514554424684e-16,
    2.3155795351040804e-16, 2.3327909928004356e-16, 2.3498902453470955e-16, 2.3668815235791604e-16,
    2.3837688840454243e-16, 2.4005562198135063e-16, 2.4172472704675025e-16, 2.433845631371103e-16,
    2.4503547622614954e-16, 2.466777995232705e-16, 2.4831185421610877e-16, 2.4993795016204524e-16,
    2.515563865329658e-16, 2.5316745241713583e-16, 2.547714273816944e-16, 2.563685819989397e-16,
    2.579591783392867e-16, 2.5954347043351707e-16, 2.6112170470670194e-16, 2.6269412038597256e-16,
    2.6426094988411895e-16, 2.658224191608307e-16, 2.6737874806323633e-16, 2.689301506472616e-16,
    2.704768354811995e-16, 2.720190059327732e-16, 2.735568604408679e-16, 2.7509059277301666e-16,
    2.7662039226963903e-16, 2.781464440759544e-16, 2.79668929362423e-16, 2.8118802553450207e-16,
    2.827039064324479e-16, 2.842167425218406e-16, 2.8572670107546015e-16, 2.87233946347098e-16,
    2.887386397378482e-16, 2.9024093995538423e-16, 2.9174100316669455e-16, 2.9323898314471816e-16,
    2.947350314092935e-16, 2.9622929736280665e-16, 2.977219284209029e-16, 2.992130701386013e-16,
    3.007028663321331e-16, 3.0219145919680615e-16, 3.036789894211802e-16, 3.051655962978219e-16,
    3.0665141783089545e-16, 3.081365908408297e-16, 3.0962125106629225e-16, 3.111055332636893e-16,
    3.125895713043999e-16, 3.140734982699446e-16, 3.1555744654528006e-16, 3.1704154791040285e-16,
    3.1852593363044065e-16, 3.2001073454440114e-16, 3.214960811527447e-16, 3.2298210370394156e-16,
    3.244689322801698e-16, 3.2595669688230784e-16, 3.2744552751437067e-16, 3.2893555426753697e-16,
    3.3042690740391284e-16, 3.3191971744017523e-16, 3.3341411523123725e-16, 3.3491023205407785e-16,
    3.364081996918765e-16, 3.37908150518595e-16, 3.394102175841489e-16, 3.409145347003126e-16,
    3.424212365275018e-16, 3.4393045866258313e-16, 3.454423377278584e-16, 3.4695701146137835e-16,
    3.4847461880874137e-16, 3.499953000165381e-16, 3.5151919672760744e-16, 3.53046452078274e-16,
    3.5457721079774357e-16, 3.5611161930983884e-16, 3.5764982583726505e-16, 3.59191980508603e-16,
    3.6073823546823514e-16, 3.6228874498941915e-16, 3.6384366559073444e-16, 3.65403156156137e-16,
    3.669673780588701e-16, 3.685364952894914e-16, 3.7011067458828983e-16, 3.716900855823823e-16,
    3.7327490092779435e-16, 3.7486529645684887e-16, 3.7646145133120287e-16, 3.7806354820089604e-16,
    3.7967177336979443e-16, 3.8128631696783774e-16, 3.829073731305243e-16, 3.8453514018609596e-16,
    3.8616982085091493e-16, 3.878116224335587e-16, 3.894607570481926e-16, 3.9111744183782054e-16,
    3.9278189920805415e-16, 3.944543570720877e-16, 3.9613504910761354e-16, 3.9782421502646826e-16,
    3.995221008578565e-16, 4.012289592460629e-16, 4.029450497636328e-16, 4.04670639241075e-16,
    4.0640600211422504e-16, 4.0815142079049387e-16, 4.0990718603532664e-16, 4.1167359738030257e-16,
    4.134509635544236e-16, 4.1523960294026883e-16, 4.170398440568316e-16, 4.1885202607101123e-16,
    4.206764993399015e-16, 4.2251362598620494e-16, 4.243637805093078e-16, 4.262273504347798e-16,
    4.2810473700531167e-16, 4.2999635591638323e-16, 4.3190263810026294e-16, 4.338240305622791e-16,
    4.357609972736849e-16, 4.3771402012585875e-16, 4.3968359995105214e-16, 4.4167025761542035e-16,
    4.4367453519065673e-16, 4.456969972112043e-16, 4.477382320247534e-16, 4.49798853244555e-16,
    4.518795013130059e-16, 4.539808451870034e-16, 4.561035841567422e-16, 4.582484498109567e-16,
    4.604162081631153e-16, 4.626076619547846e-16, 4.648236531543207e-16, 4.670650656712631e-16,
    4.693328283093329e-16, 4.716279179838351e-16, 4.739513632325867e-16, 4.763042480533137e-16,
    4.786877161048723e-16, 4.811029753147417e-16, 4.835513029411525e-16, 4.860340511450812e-16,
    4.885526531353603e-16, 4.91108629959527e-16, 4.937035980240335e-16, 4.963392774403987e-16,
    4.990175013091822e-16, 5.017402260718089e-16, 5.045095430818727e-16, 5.073276915733542e-16,
    5.101970732341562e-16, 5.131202686306784e-16, 5.161000557743228e-16, 5.191394311757699e-16,
    5.222416338000234e-16, 5.254101724177597e-16, 5.286488569504945e-16, 5.3196183453384e-16,
    5.353536311816497e-16, 5.388292001334053e-16, 5.423939782201712e-16, 5.46053951907478e-16,
    5.498157350892814e-16, 5.536866612467876e-16, 5.576748932926576e-16, 5.617895553555417e-16,
    5.660408920082422e-16, 5.704404621291389e-16, 5.750013768919895e-16, 5.797385945724594e-16,
    5.846692893455479e-16, 5.898133176477899e-16, 5.951938149641444e-16, 6.008379696271908e-16,
    6.067780409333449e-16, 6.130527208725282e-16, 6.197089894581626e-16, 6.268046963301284e-16,
    6.344122407127506e-16, 6.426239659548055e-16, 6.515603317344994e-16, 6.613827885097664e-16,
    6.723150462505587e-16, 6.846803417564259e-16, 6.98971833638762e-16, 7.159994934830664e-16,
    7.372424301798799e-16, 7.658936370805573e-16, 8.113849337656484e-16,
], np.float64)
# fmt: on

__all__ = [
    "MASK32",
    "MULTIPLIER",
    "ZIGGURAT_KI",
    "ZIGGURAT_WI",
    "Words",
    "bounded",
    "rejection_threshold",
    "standard_normal",
]
