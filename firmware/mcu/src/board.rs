//! The LM3S6965's system control block and a volatile register helper. Only what the drivers
//! use; the register map is the datasheet's (QEMU's `stellaris` model follows it).

/// A 32-bit memory-mapped register.
#[derive(Clone, Copy)]
pub struct Reg(pub usize);

impl Reg {
    #[inline(always)]
    pub fn read(self) -> u32 {
        // SAFETY: the address is a device register of this chip, always mapped.
        unsafe { core::ptr::read_volatile(self.0 as *const u32) }
    }
    #[inline(always)]
    pub fn write(self, v: u32) {
        // SAFETY: as in `read`.
        unsafe { core::ptr::write_volatile(self.0 as *mut u32, v) }
    }
    #[inline(always)]
    pub fn modify(self, f: impl FnOnce(u32) -> u32) {
        self.write(f(self.read()));
    }
}

const SYSCTL: usize = 0x400F_E000;
const RIS: Reg = Reg(SYSCTL + 0x050);
const RCC: Reg = Reg(SYSCTL + 0x060);
pub const RCGC0: Reg = Reg(SYSCTL + 0x100);
pub const RCGC1: Reg = Reg(SYSCTL + 0x104);
pub const RCGC2: Reg = Reg(SYSCTL + 0x108);

/// The core clock after [`init_clock`]: the PLL's 200 MHz divided by 4, the part's maximum.
pub const SYSCLK_HZ: u32 = 50_000_000;

/// Runs the core at 50 MHz from the PLL, in the datasheet's order (bypass the PLL, set the
/// crystal, power the PLL, set the divider, wait for lock, leave bypass). QEMU derives the
/// clock from SYSDIV alone and reports lock at once; the wait is bounded so a part whose PLL
/// never locks still boots (on the bypass clock, and its time base then runs slow).
pub fn init_clock() {
    const BYPASS: u32 = 1 << 11;
    const USESYSDIV: u32 = 1 << 22;
    const PWRDN: u32 = 1 << 13;
    const OEN: u32 = 1 << 12;
    const XTAL_MASK: u32 = 0xF << 6;
    const XTAL_8MHZ: u32 = 0xE << 6;
    const OSCSRC_MASK: u32 = 0x3 << 4;
    const SYSDIV_MASK: u32 = 0xF << 23;
    const SYSDIV_4: u32 = 3 << 23;
    const PLLLRIS: u32 = 1 << 6;
    RCC.modify(|v| (v | BYPASS) & !USESYSDIV);
    RCC.modify(|v| (v & !(XTAL_MASK | OSCSRC_MASK | PWRDN | OEN)) | XTAL_8MHZ);
    RCC.modify(|v| (v & !SYSDIV_MASK) | SYSDIV_4 | USESYSDIV);
    for _ in 0..100_000 {
        if RIS.read() & PLLLRIS != 0 {
            break;
        }
    }
    RCC.modify(|v| v & !BYPASS);
}
