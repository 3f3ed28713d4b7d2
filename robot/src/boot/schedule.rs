//! When today's tour may start: the store's opening time on the local calendar, minus the lead
//! time, in absolute time (so a 90-minute lead is 90 real minutes across a DST change), and the
//! window after it in which starting is still worth it.

use jiff::civil::{Date, Time};
use jiff::tz::TimeZone;
use jiff::{SignedDuration, Timestamp, Zoned};

#[derive(Debug, thiserror::Error)]
pub enum ScheduleError {
    #[error("schedule.hours.{day}: {value:?} is not \"HH:MM-HH:MM\" (opening before closing) or \"closed\"")]
    BadHours { day: &'static str, value: String },
    #[error("schedule.hours: the store is closed every day")]
    NeverOpen,
    #[error("schedule.time_zone: {name:?} is not in the system time zone database: {error}")]
    BadZone { name: String, error: String },
    #[error("schedule: date arithmetic out of range: {0}")]
    Range(#[from] jiff::Error),
}

/// Weekday keys, Monday first (jiff's Monday-zero offset indexes them).
pub const DAYS: [&str; 7] = ["mon", "tue", "wed", "thu", "fri", "sat", "sun"];

/// One day's opening hours, local wall-clock time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Hours {
    pub open: Time,
    pub close: Time,
}

impl Hours {
    /// `"HH:MM-HH:MM"` or `"closed"` (`None`).
    pub fn parse(day: &'static str, value: &str) -> Result<Option<Self>, ScheduleError> {
        let bad = || ScheduleError::BadHours {
            day,
            value: value.to_string(),
        };
        if value.trim() == "closed" {
            return Ok(None);
        }
        let (a, b) = value.split_once('-').ok_or_else(bad)?;
        let time = |s: &str| -> Result<Time, ScheduleError> {
            let (h, m) = s.trim().split_once(':').ok_or_else(bad)?;
            let h: i8 = h.parse().map_err(|_| bad())?;
            let m: i8 = m.parse().map_err(|_| bad())?;
            Time::new(h, m, 0, 0).map_err(|_| bad())
        };
        let (open, close) = (time(a)?, time(b)?);
        if open >= close {
            return Err(bad());
        }
        Ok(Some(Self { open, close }))
    }
}

/// One day's tour window.
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    /// The local date the store opens on.
    pub date: Date,
    pub hours: Hours,
    pub opening: Zoned,
    /// The planned start: opening minus the lead time.
    pub start: Zoned,
    /// After this the tour would not finish before opening: the day is missed.
    pub latest: Zoned,
}

/// What the robot should do next.
#[derive(Debug, Clone, PartialEq)]
pub struct Next {
    /// Today's window, already over and not done: report it missed.
    pub missed: Option<Window>,
    /// The next window not yet over (it may already have begun: start now).
    pub upcoming: Window,
}

#[derive(Debug, Clone)]
pub struct Schedule {
    zone: TimeZone,
    zone_name: String,
    lead: SignedDuration,
    window: SignedDuration,
    week: [Option<Hours>; 7],
}

impl Schedule {
    pub fn new(
        zone_name: &str,
        lead: SignedDuration,
        window: SignedDuration,
        week: [Option<Hours>; 7],
    ) -> Result<Self, ScheduleError> {
        let zone = TimeZone::get(zone_name).map_err(|e| ScheduleError::BadZone {
            name: zone_name.to_string(),
            error: e.to_string(),
        })?;
        if week.iter().all(Option::is_none) {
            return Err(ScheduleError::NeverOpen);
        }
        Ok(Self {
            zone,
            zone_name: zone_name.to_string(),
            lead,
            window,
            week,
        })
    }

    pub fn zone(&self) -> &TimeZone {
        &self.zone
    }

    pub fn zone_name(&self) -> &str {
        &self.zone_name
    }

    pub fn hours(&self, date: Date) -> Option<Hours> {
        self.week[date.weekday().to_monday_zero_offset() as usize]
    }

    /// The local date at `now`.
    pub fn today(&self, now: Timestamp) -> Date {
        now.to_zoned(self.zone.clone()).date()
    }

    /// The window of `date`, or `None` when the store is closed that day. An opening time that
    /// falls in a DST gap is taken as the first valid local time after it.
    pub fn window_on(&self, date: Date) -> Result<Option<Window>, ScheduleError> {
        let Some(hours) = self.hours(date) else {
            return Ok(None);
        };
        let opening = date.to_datetime(hours.open).to_zoned(self.zone.clone())?;
        let start = opening
            .timestamp()
            .checked_sub(self.lead)?
            .to_zoned(self.zone.clone());
        let latest = start
            .timestamp()
            .checked_add(self.window)?
            .to_zoned(self.zone.clone());
        Ok(Some(Window {
            date,
            hours,
            opening,
            start,
            latest,
        }))
    }

    /// The next window at `now`, skipping closed days and the day already `done`. A window
    /// begun before a lead time past midnight belongs to the next date, so yesterday's date is
    /// looked at too.
    pub fn next(&self, now: Timestamp, done: Option<Date>) -> Result<Next, ScheduleError> {
        let today = self.today(now);
        let mut date = today.yesterday()?;
        let mut missed = None;
        // A week and two days covers every weekday after yesterday and today.
        for _ in 0..9 {
            if done.is_none_or(|d| date > d) {
                if let Some(w) = self.window_on(date)? {
                    if w.latest.timestamp() >= now {
                        return Ok(Next {
                            missed,
                            upcoming: w,
                        });
                    }
                    if w.date == today {
                        missed = Some(w);
                    }
                }
            }
            date = date.tomorrow()?;
        }
        Err(ScheduleError::NeverOpen)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn week(days: &[(&'static str, &str)]) -> [Option<Hours>; 7] {
        let mut w = [None; 7];
        for (day, v) in days {
            let i = DAYS.iter().position(|d| d == day).unwrap();
            w[i] = Hours::parse(day, v).unwrap();
        }
        w
    }

    fn ts(s: &str) -> Timestamp {
        s.parse().unwrap()
    }

    fn berlin() -> Schedule {
        let all: Vec<(&'static str, &str)> = DAYS
            .iter()
            .map(|d| (*d, if *d == "sun" { "closed" } else { "08:00-20:00" }))
            .collect();
        Schedule::new(
            "Europe/Berlin",
            SignedDuration::from_mins(90),
            SignedDuration::from_mins(30),
            week(&all),
        )
        .unwrap()
    }

    #[test]
    fn the_start_keeps_the_local_opening_across_the_spring_dst_change() {
        let s = berlin();
        // Saturday 2026-03-28 is CET (+01:00); Monday 2026-03-30 is CEST (+02:00).
        let sat = s.window_on("2026-03-28".parse().unwrap()).unwrap().unwrap();
        assert_eq!(sat.start.timestamp(), ts("2026-03-28T05:30:00Z"));
        let mon = s.window_on("2026-03-30".parse().unwrap()).unwrap().unwrap();
        assert_eq!(mon.start.timestamp(), ts("2026-03-30T04:30:00Z"));
        assert_eq!(mon.start.time(), Time::new(6, 30, 0, 0).unwrap());
        assert_eq!(mon.latest.timestamp(), ts("2026-03-30T05:00:00Z"));
    }

    #[test]
    fn a_lead_over_the_night_of_a_dst_change_counts_real_minutes() {
        // Opening 03:30 local on the Sunday clocks go forward at 02:00: 3 hours before it is
        // 23:30 the evening before in CET, 4 wall-clock hours earlier.
        let s = Schedule::new(
            "Europe/Berlin",
            SignedDuration::from_mins(180),
            SignedDuration::from_mins(60),
            week(&[("sun", "03:30-12:00")]),
        )
        .unwrap();
        let w = s.window_on("2026-03-29".parse().unwrap()).unwrap().unwrap();
        assert_eq!(w.opening.timestamp(), ts("2026-03-29T01:30:00Z"));
        assert_eq!(w.start.timestamp(), ts("2026-03-28T22:30:00Z"));
        assert_eq!(w.start.date(), "2026-03-28".parse::<Date>().unwrap());
        // Booted Saturday evening: the window that begins before midnight is the next one.
        let n = s.next(ts("2026-03-28T22:00:00Z"), None).unwrap();
        assert_eq!(n.upcoming.date, "2026-03-29".parse::<Date>().unwrap());
        assert!(n.missed.is_none());
    }

    #[test]
    fn closed_days_are_skipped() {
        let s = berlin();
        // Saturday 2026-12-19 after the window: Sunday is closed, so Monday.
        let n = s.next(ts("2026-12-19T12:00:00Z"), None).unwrap();
        assert_eq!(n.upcoming.date, "2026-12-21".parse::<Date>().unwrap());
        assert_eq!(n.upcoming.start.timestamp(), ts("2026-12-21T05:30:00Z"));
        // Saturday's window was missed (booted after its latest start).
        assert_eq!(
            n.missed.map(|w| w.date),
            Some("2026-12-19".parse().unwrap())
        );
        // Already done today: nothing missed.
        let n = s
            .next(
                ts("2026-12-19T12:00:00Z"),
                Some("2026-12-19".parse().unwrap()),
            )
            .unwrap();
        assert!(n.missed.is_none());
        assert_eq!(s.window_on("2026-12-20".parse().unwrap()).unwrap(), None);
    }

    #[test]
    fn inside_the_window_the_tour_starts_now_and_done_days_wait_for_tomorrow() {
        let s = berlin();
        let now = ts("2026-12-14T05:45:00Z");
        let n = s.next(now, None).unwrap();
        assert_eq!(n.upcoming.date, "2026-12-14".parse::<Date>().unwrap());
        assert!(n.upcoming.start.timestamp() <= now && now <= n.upcoming.latest.timestamp());
        let n = s.next(now, Some("2026-12-14".parse().unwrap())).unwrap();
        assert_eq!(n.upcoming.date, "2026-12-15".parse::<Date>().unwrap());
    }

    #[test]
    fn bad_hours_and_zones_are_named() {
        for bad in ["8-20", "08:00", "20:00-08:00", "25:00-26:00", "open"] {
            let e = Hours::parse("tue", bad).unwrap_err().to_string();
            assert!(e.contains("schedule.hours.tue"), "{bad}: {e}");
        }
        let e = Schedule::new(
            "Mars/Olympus",
            SignedDuration::ZERO,
            SignedDuration::ZERO,
            week(&[("mon", "08:00-09:00")]),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("schedule.time_zone") && e.contains("Mars/Olympus"),
            "{e}"
        );
        assert!(matches!(
            Schedule::new("UTC", SignedDuration::ZERO, SignedDuration::ZERO, [None; 7]),
            Err(ScheduleError::NeverOpen)
        ));
    }
}
