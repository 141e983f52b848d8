"""The ULX3S board top: PLL, DVI on the GPDI connector, LEDs, buttons, and the machine.

Clock domains (one EHXPLLL from the 25 MHz oscillator on G2):

* ``fast``  - 5x the pixel clock (125 MHz): the DDR serialiser, 2 bits per clock;
* ``pixel`` - 25 MHz: VGA timing, frame-buffer read, TMDS encoding;
* ``sync``  - the ray tracer's clock (``ray_mhz``, 75 MHz by default).

Every domain's reset is held until the PLL locks. LED 0 shows lock, LED 1 blinks with the
video frames (twice a second), LED 2 toggles with every ray-traced frame.
"""

from amaranth import Module, Signal, DomainRenamer, Elaboratable
from amaranth.lib import io

from crema_hw.flow import DEVICE_RESOURCES
from crema_hw.gateware.video import (DVIEncoder, DVIPHY, MODE_640x480_60, TestPattern,
                                     VGATiming)
from .pll import ECP5PLL, plan_pll

__all__ = ["VARIANTS", "platform_for", "ULX3STop", "plan_clocks"]

VARIANTS = tuple(DEVICE_RESOURCES)


def platform_for(variant):
    """The amaranth-boards platform of a ULX3S variant ("12F", "25F", "45F", "85F")."""
    from amaranth_boards import ulx3s
    classes = {"12F": ulx3s.ULX3S_12F_Platform, "25F": ulx3s.ULX3S_25F_Platform,
               "45F": ulx3s.ULX3S_45F_Platform, "85F": ulx3s.ULX3S_85F_Platform}
    if variant not in classes:
        raise ValueError(f"unknown ULX3S variant {variant!r}; choose one of {', '.join(classes)}")
    return classes[variant]()


def plan_clocks(ray_mhz, mode=MODE_640x480_60):
    """PLL plan for (fast, pixel, sync); the ray clock is never faster than asked."""
    return plan_pll(25.0, (5 * mode.pixel_mhz, mode.pixel_mhz, ray_mhz), tolerance=0.05)


class ULX3STop(Elaboratable):
    """The whole board design.

    ``picture`` is a component with an ``x``, ``y`` input and ``pixel`` output (the test
    pattern, or the frame-buffer reader of the ray tracer) living in the ``pixel`` domain;
    ``engine`` (optional) is the ray tracer in the ``sync`` domain, with ``frame_done``
    and, if it has them, ``buttons`` inputs for camera control.
    """

    def __init__(self, *, ray_mhz=75.0, picture=None, engine=None, mode=MODE_640x480_60):
        self.ray_mhz = ray_mhz
        self.mode = mode
        self.plan = plan_clocks(ray_mhz, mode)
        self.picture = picture
        self.engine = engine

    @property
    def clocks_mhz(self):
        fast, pixel, ray = self.plan.outputs
        return {"fast": fast, "pixel": pixel, "sync": ray}

    def elaborate(self, platform):
        m = Module()
        clk = platform.request("clk25", dir="-")
        m.submodules.clk25 = clk_buf = io.Buffer("i", clk)
        m.submodules.pll = pll = ECP5PLL(clk_buf.i, self.plan, ("fast", "pixel", "sync"))
        m.domains += pll.clock_domains()

        pixel = DomainRenamer("pixel")
        m.submodules.timing = timing = pixel(VGATiming(self.mode))
        picture = self.picture if self.picture is not None else TestPattern(self.mode)
        m.submodules.picture = pixel(picture)
        m.submodules.dvi = dvi = pixel(DVIEncoder())
        # the picture is combinational from (x, y); syncs are delayed to match
        m.d.comb += [picture.x.eq(timing.x), picture.y.eq(timing.y)]
        lag = getattr(picture, "latency", 0)
        de, hs, vs = timing.active, timing.hsync, timing.vsync
        for i in range(lag):
            de_r, hs_r, vs_r = Signal(name=f"de{i}"), Signal(name=f"hs{i}"), Signal(name=f"vs{i}")
            m.d.pixel += [de_r.eq(de), hs_r.eq(hs), vs_r.eq(vs)]
            de, hs, vs = de_r, hs_r, vs_r
        m.d.comb += [dvi.pixel.eq(picture.pixel), dvi.de.eq(de), dvi.hsync.eq(hs),
                     dvi.vsync.eq(vs)]
        hdmi = platform.request("hdmi", 0, dir={"clk": "-", "d": "-", "cec": "-", "eth": "-",
                                                  "scl": "-", "sda": "-"})
        m.submodules.phy = phy = DVIPHY(hdmi)
        m.d.comb += phy.lanes.eq(dvi.lanes)

        leds = []
        for i in range(3):
            m.submodules[f"led{i}"] = b = io.Buffer("o", platform.request("led", i, dir="-"))
            leds.append(b.o)
        m.d.comb += leds[0].eq(pll.locked)
        frames = Signal(5)
        with m.If(timing.frame_start):
            m.d.pixel += frames.eq(frames + 1)
        m.d.comb += leds[1].eq(frames[4])
        if self.engine is not None:
            m.submodules.engine = self.engine
            if hasattr(picture, "fb_addr"):
                m.d.comb += [self.engine.fb_read.addr.eq(picture.fb_addr),
                             picture.fb_data.eq(self.engine.fb_read.data)]
            toggle = Signal()
            with m.If(self.engine.frame_done):
                m.d.sync += toggle.eq(~toggle)
            m.d.comb += leds[2].eq(toggle)
            if hasattr(self.engine, "buttons"):
                names = ("button_up", "button_down", "button_left", "button_right",
                         "button_fire")
                for i, name in enumerate(names):
                    idx = 0
                    b = io.Buffer("i", platform.request(name, idx, dir="-"))
                    m.submodules[f"btn{i}"] = b
                    m.d.comb += self.engine.buttons[i].eq(b.i)
        return m
