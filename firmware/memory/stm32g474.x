/* STM32G474RE (RM0440 "Embedded SRAM" and memory map, DS12288; a category 3 device):
     flash     512 KiB  0x0800_0000
     SRAM1      80 KiB  0x2000_0000 .. 0x2001_3FFF
     SRAM2      16 KiB  0x2001_4000 .. 0x2001_7FFF  (contiguous with SRAM1; parity, kept in Stop)
     CCM SRAM   32 KiB  0x1000_0000 .. 0x1000_7FFF  (zero wait states on I-Code/D-Code), ALSO
                        aliased at 0x2001_8000 .. 0x2001_FFFF, right above SRAM2.
   RAM is SRAM1 + SRAM2 only (96 KiB): it must not run into the CCM alias at 0x2001_8000, or
   .bss or the stack would share bytes with the code in CCM SRAM (below) through its other
   address.
   Stack: cortex-m-rt's default, the top of RAM (_stack_start = 0x2001_8000, the end of SRAM2),
   growing down toward .bss; it gets what .data/.bss leave of the 96 KiB (the static RAM budget,
   32 KiB, is checked by scripts/firmware-build). The assertion below holds it there.
   CCM: its own region, at its I-Code address, holding the section .ccmram below. */
MEMORY
{
  FLASH  : ORIGIN = 0x08000000, LENGTH = 512K
  RAM    : ORIGIN = 0x20000000, LENGTH = 96K
  CCMRAM : ORIGIN = 0x10000000, LENGTH = 32K
}

/* Region start addresses for code that places data or code explicitly. */
_sram1_start = 0x20000000;
_sram2_start = 0x20014000;
_ccmram_alias_start = 0x20018000;

/* The control step's code, executed from CCM SRAM: zero wait states on the I-Code bus, where
   flash at 170 MHz has 4 behind the ART cache (1 KiB of instructions against ~10 KiB that one
   step runs through; docs/firmware.md, "Code in CCM SRAM"). Its load image is in flash, right
   after the vector table; firmware::board::stm32g474::init_ccmram copies it (with any
   .ccmram.data) before main calls into it. What goes in:
   - firmware::app's node_receive, the node's handling of a frame with the control law
     inlined into it, by its (mangled) name, and `.ccmram.*` input sections (none today: a
     #[link_section] counts as unsafe code, which the crate denies);
   - the out-of-line functions it calls on the way to TorqueCmd, also by name: the
     backlash model and its inverse, the controller's out-of-line parts, the f32 math kernels and
     VSQRT, and the frame codec (decode, encode, the cycle-bound CRC, the exact f32 encoder).
   scripts/firmware-build checks in the linked image that these symbols lie in CCM SRAM
   (CCM_SYMBOLS there), so a rename that drops one from a pattern fails the build.
   Data stays in SRAM1/2 (zero wait states on the S-bus, in parallel with the instruction
   fetches from CCM): state and stack in CCM would share its bus with those fetches. */
SECTIONS
{
  .ccmram : ALIGN(8)
  {
    __sccmram = .;
    *(.ccmram .ccmram.*)
    /* The node: the frame entry, the sensor-set assembly, the step (the law inlined), the
       cycle-start checks, the per-arm preparation's entry and the frame sink. */
    *(.text.*8firmware3app12node_receive*)
    *(.text.*4Node6on_set*)
    *(.text.*4Node9continues*)
    *(.text.*4Node16take_cycle_start*)
    *(.text.*9Assembler5offer*)
    *(.text.*12Plausibility5joint*)
    *(.text.*8FrameBuf*12send_message*)
    *(.text.*10ControlLaw11prepare_arm*)
    /* The law's out-of-line parts on the way to TorqueCmd: the backlash model and its
       inverse, the first step's and the unprepared step's parts, VSQRT. */
    *(.text.*9ctrl_core10hysteresis*)
    *(.text.*10Controller*command_filter_accel_with*)
    *(.text.*10Controller*start_forces*)
    *(.text.*10Controller*step_fallback*)
    *(.text.ctrl_core_vsqrt_f32)
    /* The frame codec: decode, encode, the cycle-bound CRC, the exact f32 encoder. */
    *(.text.*12can_protocol6frames*)
    *(.text.*12can_protocol6signal*)
    . = ALIGN(8);
    __eccmram = .;
  } > CCMRAM AT > FLASH
  __siccmram = LOADADDR(.ccmram);
}
INSERT BEFORE .text;

/* .text after the load image of .ccmram (cortex-m-rt places it right after the vector table
   otherwise, where that image is). */
_stext = ALIGN(__siccmram + SIZEOF(.ccmram), 8);

ASSERT(ORIGIN(RAM) + LENGTH(RAM) == _ccmram_alias_start,
  "memory.x: RAM must end where the CCM SRAM alias begins (SRAM1 + SRAM2 = 96 KiB)");
ASSERT(_stack_start <= _ccmram_alias_start,
  "memory.x: the stack must start below the CCM SRAM alias at 0x2001_8000");
ASSERT(__siccmram >= ORIGIN(FLASH) && __siccmram + SIZEOF(.ccmram) <= _stext,
  "memory.x: the load image of .ccmram must lie in flash, before .text");
