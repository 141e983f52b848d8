"""The ULX3S board top: PLL, DVI on the GPDI connector, LEDs, buttons, and the machine.

Clock domains (one EHXPLLL from the 25 MHz oscillator on G2):

* ``fast``  - 5x the pixel clock (125 MHz): the DDR serialiser, 2 bits per clock;
* ``pixel`` - 25 MHz: VGA timing, frame-buffer read, TMDS encoding;
* ``sync``  - the ray tracer's clock (``ray_mhz``, 75 MHz by default);
* ``sdram`` - (a design with its frame in the SDRAM) the ``sync`` clock, which the
  controller runs at; a fourth PLL output at the same frequency, shifted in phase
  (:func:`boards.sdram.plan_sdram_io`), is the part's clock.

Every domain's reset is held until the PLL locks. LED 0 shows lock, LED 1 blinks with the
video frames (twice a second), LED 2 toggles with every ray-traced frame. LED 7 lights
when the scene ROM was refused (the screen is then plain red), LEDs 5 and 6 give the
code: 1 = not a scene ROM of this format, 2 = made for another design, 3 = corrupt.
"""

from amaranth import (ClockDomain, ClockSignal, DomainRenamer, Elaboratable, Instance, Module,
                      ResetSignal, Signal)
from amaranth.lib import io, wiring

from crema_hw.flow import DEVICE_RESOURCES
from crema_hw.gateware.framebuffer import FrameBuffer
from crema_hw.gateware.sdramfb import (SDRAMFrameBuffer, connect_reader, connect_writer,
                                       hold_margin_for)
from crema_hw.gateware.video import DVIPHY, MODE_640x480_60, VideoPipeline
from crema_hw.sdram_timing import ULX3S_SDRAM
from .pll import ECP5PLL, plan_pll
from .sdram import SDRAMPins, plan_sdram_io

__all__ = ["VARIANTS", "platform_for", "ULX3STop", "plan_clocks", "plan_sdram_clocks"]

VARIANTS = tuple(DEVICE_RESOURCES)


def platform_for(variant):
    """The amaranth-boards platform of a ULX3S variant ("12F", "25F", "45F", "85F")."""
    from amaranth_boards import ulx3s
    classes = {"12F": ulx3s.ULX3S_12F_Platform, "25F": ulx3s.ULX3S_25F_Platform,
               "45F": ulx3s.ULX3S_45F_Platform, "85F": ulx3s.ULX3S_85F_Platform}
    if variant not in classes:
        raise ValueError(f"unknown ULX3S variant {variant!r}; choose one of {', '.join(classes)}")
    return classes[variant]()


def plan_clocks(ray_mhz, mode=MODE_640x480_60, *, sdram=False):
    """PLL plan for (fast, pixel, sync), and with ``sdram`` the SDRAM part's clock at the
    ray clock's frequency; the ray clock is never faster than asked."""
    outs = (5 * mode.pixel_mhz, mode.pixel_mhz, ray_mhz) + ((ray_mhz,) if sdram else ())
    return plan_pll(25.0, outs, tolerance=0.05)


def plan_sdram_clocks(ray_mhz, mode=MODE_640x480_60):
    """The PLL plan with the SDRAM part's clock, and the part's clocking on the ray clock
    it gives (:func:`boards.sdram.plan_sdram_io`: phase and read delay)."""
    plan = plan_clocks(ray_mhz, mode, sdram=True)
    return plan, plan_sdram_io(ULX3S_SDRAM, plan.outputs[2], plan.f_vco)


class ULX3STop(Elaboratable):
    """The whole board design: PLL, the ray tracer (``engine``, in the ``sync`` domain), the
    frame buffer between the two clocks, the :class:`VideoPipeline` in the ``pixel`` domain
    and the DVI PHY. Without an engine the video pipeline shows the test pattern.

    ``engine`` is a :class:`crema_hw.system.RayTracer` (or anything with its ``pixels``
    write port, ``frame_done`` and ``buttons`` members and a ``design`` with the frame's
    ``width`` and ``height``). A double-buffered engine (its design's frame in the SDRAM)
    writes into the :class:`~crema_hw.gateware.sdramfb.SDRAMFrameBuffer`, whose
    controller drives the ``sdram`` resource (:attr:`sdram_io`, the clocking's plan).
    """

    def __init__(self, *, ray_mhz=75.0, engine=None, mode=MODE_640x480_60):
        self.ray_mhz = ray_mhz
        self.mode = mode
        self.engine = engine
        self.sdram = engine is not None and engine.double_buffered
        if self.sdram:
            self.plan, self.sdram_io = plan_sdram_clocks(ray_mhz, mode)
        else:
            self.plan, self.sdram_io = plan_clocks(ray_mhz, mode), None
        frame = None if engine is None else (engine.design.width, engine.design.height)
        self.video = VideoPipeline(mode, frame=frame, line_buffer=self.sdram)

    @property
    def clocks_mhz(self):
        fast, pixel, ray = self.plan.outputs[:3]
        return {"fast": fast, "pixel": pixel, "sync": ray}

    def elaborate(self, platform):
        m = Module()
        clk = platform.request("clk25", dir="-")
        m.submodules.clk25 = clk_buf = io.Buffer("i", clk)
        if self.sdram:
            pll = ECP5PLL(clk_buf.i, self.plan, ("fast", "pixel", "sync", "sdram_clk"),
                          phases={"sdram_clk": self.sdram_io.phase_steps}, pins=("sdram_clk",))
        else:
            pll = ECP5PLL(clk_buf.i, self.plan, ("fast", "pixel", "sync"))
        m.submodules.pll = pll
        m.domains += pll.clock_domains()

        m.submodules.video = video = DomainRenamer("pixel")(self.video)
        hdmi = platform.request("hdmi", 0, dir={"clk": "-", "d": "-", "cec": "-", "eth": "-",
                                                  "scl": "-", "sda": "-"})
        m.submodules.phy = phy = DVIPHY(hdmi)
        m.d.comb += phy.lanes.eq(video.lanes)

        leds = []
        for i in range(8 if self.engine is not None else 3):
            m.submodules[f"led{i}"] = b = io.Buffer("o", platform.request("led", i, dir="-"))
            leds.append(b.o)
        m.d.comb += leds[0].eq(pll.locked)
        frames = Signal(5)
        with m.If(video.frame_start):
            m.d.pixel += frames.eq(frames + 1)
        m.d.comb += leds[1].eq(frames[4])
        if self.engine is not None:
            eng = self.engine
            m.submodules.engine = eng
            d = eng.design
            if self.sdram:
                self._sdram(m, platform, eng, video, pll.pin_clocks["sdram_clk"])
            else:
                m.submodules.fb = fb = FrameBuffer(d.width, d.height, write_domain="sync",
                                                   read_domain="pixel")
                wiring.connect(m, eng.pixels, fb.write)
                wiring.connect(m, video.fb, fb.read)
            toggle = Signal()
            with m.If(eng.frame_done):
                m.d.sync += toggle.eq(~toggle)
            m.d.comb += leds[2].eq(toggle)
            # a refused scene ROM: LED 7 on, LEDs 5 and 6 the code (crema_hw.spec.ROM_*)
            m.d.comb += [leds[5].eq(eng.error[0]), leds[6].eq(eng.error[1]),
                         leds[7].eq(eng.error != 0)]
            if d.scene_in == "flash":
                self._flash(m, platform, eng.flash)
                self._uart(m, platform, eng)
            names = (("button_up", 0), ("button_down", 0), ("button_left", 0),
                     ("button_right", 0), ("button_fire", 0), ("button_fire", 1))
            for i, (name, number) in enumerate(names):
                b = io.Buffer("i", platform.request(name, number, dir="-"))
                m.submodules[f"btn{i}"] = b
                m.d.comb += eng.buttons[i].eq(b.i)
        return m

    def _sdram(self, m, platform, eng, video, part_clock):
        """The frame in the SDRAM: the controller in the ray clock (domain ``sdram``, the
        ``sync`` clock), the ray tracer writing one frame while the video reads the other
        row by row, the pins through the I/O cells' registers."""
        d = eng.design
        m.domains.sdram = ClockDomain("sdram")
        m.d.comb += [ClockSignal("sdram").eq(ClockSignal("sync")),
                     ResetSignal("sdram").eq(ResetSignal("sync"))]
        m.submodules.fb = fb = SDRAMFrameBuffer(
            d.width, d.height, clock_mhz=self.plan.outputs[2],
            read_delay=self.sdram_io.read_delay, write_domain="sync", read_domain="pixel",
            hold_margin=hold_margin_for(d.units))
        connect_writer(m, fb, eng)
        connect_reader(m, fb, video)
        m.submodules.sdram_pins = SDRAMPins(fb.ctrl, platform.request("sdram", 0, dir="-"),
                                            part_clock)

    @staticmethod
    def _uart(m, platform, eng):
        """The serial link's lines on the FTDI's UART (``uart`` resource): ``rx`` from the
        host into the ray tracer's synchronising flip-flops, ``tx`` back."""
        uart = platform.request("uart", 0, dir={k: "-" for k in ("rx", "tx", "rts", "dtr")})
        m.submodules.uart_rx = rx = io.Buffer("i", uart.rx)
        m.submodules.uart_tx = tx = io.Buffer("o", uart.tx)
        m.d.comb += [eng.rx.eq(rx.i), tx.o.eq(eng.tx)]

    @staticmethod
    def _flash(m, platform, pins):
        """The scene's SPI flash (the configuration flash): chip select and data through
        the ``spi_flash`` resource, the clock through the ECP5's ``USRMCLK`` (the
        configuration clock pin is no user pin); hold and write protect off."""
        spi = platform.request("spi_flash", 0, dir={k: "-" for k in
                                                     ("cs", "copi", "cipo", "hold", "wp")})
        for name, sig in (("cs", pins.cs), ("copi", pins.copi)):
            m.submodules[f"flash_{name}"] = b = io.Buffer("o", getattr(spi, name))
            m.d.comb += b.o.eq(sig)
        for name in ("hold", "wp"):        # active low pins: 0 is released
            m.submodules[f"flash_{name}"] = b = io.Buffer("o", getattr(spi, name))
            m.d.comb += b.o.eq(0)
        m.submodules.flash_cipo = b = io.Buffer("i", spi.cipo)
        m.d.comb += pins.cipo.eq(b.i)
        m.submodules.usrmclk = Instance("USRMCLK", i_USRMCLKI=pins.sck, i_USRMCLKTS=0)
